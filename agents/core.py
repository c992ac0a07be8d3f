"""The seams of the agents library: what simulators, the evaluator and the learner service
call, as small typed interfaces in the spirit of Acme's ``acme/core.py``.

- ``Policy``: acting from published weights (simulators, the evaluator). Every
  ``agents/<algo>/acting.py`` policy satisfies it.
- ``Learner``: updating from minibatches and exporting the weights a ``Policy`` loads
  (the learner service). Every ``agents/<algo>/learning.py`` learner satisfies it.
- ``AgentConfig``: the settings every algorithm's config dataclass has, which the
  services read without knowing the algorithm.
- ``Decision`` and ``Exploration``: the values that cross these seams.

The interfaces are ``typing.Protocol``s: an object fits by having the methods, not by
inheriting from anything, so a test double or a wrapper (a policy that records its
choices) fits too. Weights travel as ``Weights``, named float32 arrays — the form the
protocol's weights message carries — never as torch modules.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeAlias, runtime_checkable

import numpy as np
import numpy.typing as npt

from agents.common.batch import Batch
from agents.common.spec import Observation
from hddpg.metrics import Figures

__all__ = [
    "AgentConfig",
    "Decision",
    "Exploration",
    "Learner",
    "LearnerState",
    "Observation",
    "Policy",
    "Weights",
]

Weights: TypeAlias = Mapping[str, npt.NDArray[np.float32]]
"""Acting weights as named float32 arrays (``agents.common.weights``): what the protocol's
weights message carries."""

LearnerState: TypeAlias = dict[str, object]
"""A learner's checkpoint: tensors and plain Python values only, so
``torch.load(..., weights_only=True)`` reads it back."""


@dataclass(frozen=True)
class Decision:
    """What a policy decided: ``action`` float32 in thesis units, and which actor chose it
    (for DQN: the index of the chosen fixed skill). ``values``: where the actor was chosen
    by value (h-DDPG's meta critic, DQN), the value of every choice in this state — what
    the tests' action-gap diagnostics read; None where the choice was forced or there is
    none."""

    action: npt.NDArray[np.float32]
    actor: int
    values: npt.NDArray[np.float32] | None = None


@dataclass(frozen=True)
class Exploration:
    """What simulators should explore with now: per-actor OU σ and/or ε (None = n/a)."""

    sigma: tuple[float, ...] | None
    epsilon: float | None


class AgentConfig(Protocol):
    """What every algorithm's settings dataclass holds (read-only), whatever the algorithm."""

    @property
    def n_actors(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def sensor_scale(self) -> tuple[float, ...]: ...
    @property
    def batch_size(self) -> int: ...
    @property
    def balanced(self) -> bool: ...
    @property
    def replay_capacity(self) -> int: ...
    @property
    def learning_starts(self) -> int: ...
    @property
    def updates_per_step(self) -> float: ...
    @property
    def seed(self) -> int: ...


@runtime_checkable
class Policy(Protocol):
    """Acting on the latest weights: what a simulator and the evaluator call."""

    @property
    def n_actors(self) -> int:
        """G: how many actors (DQN: fixed skills) the policy chooses among."""
        ...

    def begin_episode(self) -> None:
        """A new episode starts (fresh OU process; multi-DDPG: the next actor in turn)."""

    def act(self, obs: Observation, *, explore: bool, actor: int | None = None) -> Decision:
        """The action for ``obs``, with exploration noise / ε-greedy choice if ``explore``;
        ``actor`` forces which actor acts (tests of one skill)."""
        ...

    def load_weights(self, arrays: Weights) -> None:
        """Replace the acting weights; ``WeightsError`` (weights untouched) on a mismatch."""

    def set_exploration(
        self, sigma: Sequence[float] | None = None, epsilon: float | None = None
    ) -> None:
        """Per-actor OU σ and/or ε, as a ``Learner.exploration`` says; n/a ones are ignored."""

    def seed(self, seed: int) -> None:
        """Reseed exploration (the policy's own numpy RNG)."""


@runtime_checkable
class Learner(Protocol):
    """Updating from minibatches: what the learner service calls."""

    @property
    def algorithm(self) -> str:
        """The registry name (``agents.registry.ALGORITHMS``); checkpoints carry it."""
        ...

    @property
    def n_actors(self) -> int: ...

    @property
    def update_count(self) -> int:
        """Updates done so far (restored from a checkpoint)."""
        ...

    @property
    def batch_size(self) -> int:
        """M: the minibatch size ``update`` expects."""
        ...

    def update(self, batch: Batch) -> Figures:
        """One update on a minibatch; its figures to log, each a loss or a mean Q
        (``agents.common.learning.metrics``)."""
        ...

    def health(self, probe: Batch) -> dict[str, float]:
        """Network health on fixed probe states (``agents/common/health.py``); {} if none."""
        ...

    def overlap_branches(self, on: bool) -> None:
        """Run the update's independent branches side by side (bit-identical results)."""
        ...

    def export_weights(self) -> dict[str, npt.NDArray[np.float32]]:
        """The acting weights: what ``Policy.load_weights`` takes."""
        ...

    def exploration(self, env_steps: int) -> Exploration:
        """What simulators should explore with after ``env_steps`` environment steps."""
        ...

    def set_test_performance(self, performance: Sequence[float]) -> None:
        """Latest test score per actor (drives σ and actor-lr annealing)."""

    def state_dict(self) -> LearnerState:
        """Everything needed to resume: networks, targets, optimisers, counters, RNG."""
        ...

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        """Restore ``state_dict``'s state; ``WeightsError`` if it does not fit."""
