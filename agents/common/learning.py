"""What every learner shares: device, online and target networks, owners (optimisers with
explicit parameter lists), counters, test performance, checkpoints and weights export.

``state_dict()`` holds only tensors and plain Python values, so ``torch.save`` followed by
``torch.load(..., weights_only=True)`` restores a learner exactly.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Generic, Protocol, TypeVar, runtime_checkable

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from agents.common import health
from agents.common.acting import build_acting, check_sensor_scale
from agents.common.batch import Batch, TensorBatch
from agents.common.branches import Branches
from agents.common.device import select_device
from agents.common.health import QHealth
from agents.common.layers import LearnerNetworks
from agents.common.optim import Owner
from agents.common.schedules import performance_annealed
from agents.common.spec import ObsSpec
from agents.common.targets import soft_update
from agents.common.weights import WeightsError, export_weights
from agents.core import AgentConfig, Exploration, LearnerState
from hddpg.errors import ConfigError
from hddpg.metrics import Family, Figures

__all__ = ["Exploration", "LearnerBase", "metrics", "named"]

CHECKPOINT_FORMAT = 1


@runtime_checkable
class HasActorLr(Protocol):
    """A config with one learning rate for its actors."""

    @property
    def actor_lr(self) -> float: ...


@runtime_checkable
class AnnealsActorLr(HasActorLr, Protocol):
    """A config that can anneal its actors' learning rate (§5.2)."""

    @property
    def actor_lr_annealing(self) -> bool: ...
    @property
    def actor_lr_min(self) -> float: ...


C = TypeVar("C", bound=AgentConfig)
N = TypeVar("N", bound=LearnerNetworks)


class LearnerBase(Generic[C, N]):
    """Subclasses set ``algorithm``, build ``owners`` and implement ``update``.

    ``C`` is the algorithm's config dataclass, ``N`` its networks (``self.networks`` and
    their target copy ``self.targets``); every subclass satisfies ``agents.core.Learner``.
    """

    algorithm: str = ""

    def __init__(
        self,
        config: C,
        spec: ObsSpec,
        device: str | torch.device | None,
        build: Callable[[], N],
        n_actors: int,
    ) -> None:
        check_sensor_scale(config, spec)
        self.config, self.spec = config, spec
        self.device = select_device(device)
        self.n_actors = n_actors
        self.networks = build_acting(build, config.seed).to(self.device)
        self.targets = copy.deepcopy(self.networks)
        for p in self.targets.parameters():
            p.requires_grad_(False)
        self.owners: dict[str, Owner] = {}
        self.update_count = 0
        self.test_performance = [0.0] * n_actors
        self.actor_lr_scale: torch.Tensor | None = None  # per-actor factor on actor_lr
        self.rng = torch.Generator().manual_seed(config.seed)
        self._probe_greedy: dict[str, torch.Tensor] = {}  # for health's choice churn
        self.branches = Branches()
        """Where an update runs its independent branches (``overlap_branches``)."""

    def overlap_branches(self, on: bool) -> None:
        """Run the update's independent branches on a second thread (``Branches``); the
        results are bit-identical either way. Worth it with one torch thread and a core
        to spare; learners whose update is a line ignore it."""
        self.branches.close()
        self.branches = Branches(parallel=on)

    # -- the contract ---------------------------------------------------------------
    def update(self, batch: Batch) -> Figures:  # pragma: no cover - abstract
        raise NotImplementedError

    def health(self, probe: Batch) -> dict[str, float]:
        """Network health on fixed probe states (``agents/common/health.py``); {} if none."""
        return {}

    def _choice_health(self, name: str, q: torch.Tensor) -> QHealth:
        """``health.q_health`` of chosen-among Q-values (meta critic, DQN), with the churn
        of their greedy choices since this learner's previous health measurement on the
        same probe states."""
        h = health.q_health(q, alternatives=True, previous_greedy=self._probe_greedy.get(name))
        if h.greedy is not None:
            self._probe_greedy[name] = h.greedy
        return h

    def _measured_norms(self) -> dict[str, dict[str, float]]:
        """Each owner's norms of its latest measured update (health rows carry them); the
        next update measures its gradients again."""
        norms = {name: o.norms for name, o in self.owners.items() if o.norms}
        for o in self.owners.values():
            o.measure = True
        return norms

    def export_weights(self) -> dict[str, npt.NDArray[np.float32]]:
        """The acting weights as named float32 arrays: what ``Policy.load_weights`` takes."""
        return export_weights(self.networks.acting)

    def set_test_performance(self, performance: Sequence[float]) -> None:
        """Latest test score per actor in [0, 1] (drives σ annealing and actor-lr annealing)."""
        p = [float(x) for x in performance]
        if len(p) != self.n_actors or not all(math.isfinite(x) for x in p):
            raise ConfigError(
                f"set_test_performance: expected {self.n_actors} finite scores, got {performance!r}"
            )
        self.test_performance = p
        self._on_test_performance()

    def exploration(self, env_steps: int) -> Exploration:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def batch_size(self) -> int:
        return int(self.config.batch_size)

    def state_dict(self) -> LearnerState:
        return {
            "format": CHECKPOINT_FORMAT,
            "algorithm": self.algorithm,
            "networks": self.networks.state_dict(),
            "targets": self.targets.state_dict(),
            "optimisers": {name: o.state_dict() for name, o in self.owners.items()},
            "update_count": int(self.update_count),
            "test_performance": list(self.test_performance),
            "rng": self.rng.get_state(),
        }

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        """Restore everything ``state_dict`` saved; ``WeightsError`` if it does not fit."""
        if not isinstance(state, Mapping):
            raise WeightsError("checkpoint: expected a mapping")
        if state.get("format") != CHECKPOINT_FORMAT or state.get("algorithm") != self.algorithm:
            raise WeightsError(
                f"checkpoint: expected format {CHECKPOINT_FORMAT} of {self.algorithm!r}, got "
                f"format {state.get('format')!r} of {state.get('algorithm')!r}"
            )
        missing = {"networks", "targets", "optimisers", "update_count", "test_performance", "rng"}
        missing -= set(state)
        if missing:
            raise WeightsError(f"checkpoint: missing {sorted(missing)}")
        optimisers = _table(state, "optimisers")
        if set(optimisers) != set(self.owners):
            raise WeightsError(
                f"checkpoint.optimisers: expected {sorted(self.owners)}, got {sorted(optimisers)}"
            )
        count, rng, performance = state["update_count"], state["rng"], state["test_performance"]
        if not isinstance(count, int):
            raise WeightsError(f"checkpoint.update_count: expected an int, got {count!r}")
        if not isinstance(rng, torch.Tensor):
            raise WeightsError(f"checkpoint.rng: expected a tensor, got {type(rng).__name__}")
        if not isinstance(performance, list | tuple):
            raise WeightsError(f"checkpoint.test_performance: expected a list, got {performance!r}")
        try:
            self.networks.load_state_dict(_table(state, "networks"))
            self.targets.load_state_dict(_table(state, "targets"))
            for name, o in self.owners.items():
                o.load_state_dict(optimisers[name])
        except (RuntimeError, ValueError, KeyError) as e:
            raise WeightsError(f"checkpoint: does not fit this learner: {e}") from None
        self.update_count = count
        self.rng.set_state(rng)
        self.set_test_performance(performance)

    # -- helpers --------------------------------------------------------------------
    def ownership(self) -> dict[str, list[str]]:
        """Parameter name → the optimisers that update it (the §3.6.1 / §5.2 decision)."""
        out: dict[str, list[str]] = {n: [] for n, _ in self.networks.named_parameters()}
        for owner in self.owners.values():
            for n in owner.names:
                out[n].append(owner.name)
        return out

    def _on_test_performance(self) -> None:
        """§5.2: anneal each actor's learning rate as its test performance improves, where
        the config asks for it (``actor_lr_annealing``): μ_g = max{μ_min, (1 − p_g)·μ_π},
        the form of eq 5.3 (the thesis gives no schedule)."""
        c = self.config
        if not (isinstance(c, AnnealsActorLr) and c.actor_lr_annealing):
            return
        lr = performance_annealed(self.test_performance, c.actor_lr, c.actor_lr_min)
        # all at the base rate: no scaling (keeps restored learners bit-identical)
        if np.all(lr == c.actor_lr):
            self.actor_lr_scale = None
            return
        self.actor_lr_scale = torch.tensor(lr / c.actor_lr, dtype=torch.float32, device=self.device)

    def actor_learning_rates(self) -> list[float]:
        """The learning rate each actor currently steps with."""
        c = self.config
        if not isinstance(c, HasActorLr):
            raise ConfigError(f"{self.algorithm}: its config has no actor_lr")
        if self.actor_lr_scale is None:
            return [float(c.actor_lr)] * self.n_actors
        rates: list[float] = (self.actor_lr_scale * c.actor_lr).tolist()
        return rates

    def _tensors(self, batch: Batch, n_rewards: int | None, action_dim: int) -> TensorBatch:
        if not batch.checked:  # (replay's minibatches are: ``Batch.checked``)
            batch.check(self.spec, action_dim=action_dim, n_rewards=n_rewards)
        return batch.to_tensors(self.device)

    def _soft_update(self, phi: float) -> None:
        """Every target network follows its online network by eq 4.4."""
        soft_update(list(self.targets.parameters()), list(self.networks.parameters()), phi)


def _table(state: Mapping[str, object], key: str) -> Mapping[str, Any]:
    """``state[key]`` as the mapping a checkpoint holds there (a torch state dict)."""
    value = state[key]
    if not isinstance(value, Mapping):
        raise WeightsError(f"checkpoint.{key}: expected a mapping, got {type(value).__name__}")
    return value


def named(module: nn.Module, prefix: str) -> list[tuple[str, nn.Parameter]]:
    """``module``'s parameters named as in the root module's ``named_parameters``."""
    return [(f"{prefix}.{n}", p) for n, p in module.named_parameters()]


def metrics(
    *,
    loss: Mapping[str, torch.Tensor | float] | None = None,
    q: Mapping[str, torch.Tensor | float] | None = None,
) -> Figures:
    """An update's figures for logging, each declared a loss or a mean Q (the services
    file them by that family, ``hddpg/metrics.py``), with one device sync for all."""
    declared = [(k, v, Family.LOSS) for k, v in (loss or {}).items()]
    declared += [(k, v, Family.Q) for k, v in (q or {}).items()]
    tensors = [v.detach().float().reshape(()) for _, v, _ in declared if torch.is_tensor(v)]
    synced = iter(torch.stack(tensors).tolist() if tensors else [])
    out = Figures()
    for name, value, family in declared:
        out.record(name, next(synced) if torch.is_tensor(value) else float(value), family)
    return out
