"""The learner's state and its single-threaded steps, without any Zenoh: what the
service loop drives, and what ``bench/system_throughput.py`` feeds from memory.

It owns the algorithm's ``Learner`` (all networks), the one replay, the rate limiter,
the run's totals (transitions, global episodes, weights version) and the policy-lag
window; ``state()``/``restore()`` are the checkpoint's content.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from agents.common.batch import Batch
from agents.common.device import overlaps_branches
from hddpg.metrics import Figures
from protocol.messages import ExperienceBatch
from services.config import Experiment
from services.learner.rate_limiter import RateLimiter
from services.learner.replay import Added, Replay, ReplayStats

log = logging.getLogger(__name__)

PROBE_STATES = 256
"""Replay states of the health probe set (drawn once per learner process)."""


@dataclass
class LagWindow:
    """Policy lag of the transitions received since the last ``take``: the learner's
    newest weights version (and update count) minus those that chose each action, and in
    seconds: how long before its arrival the learner had published a newer version than
    the one that chose the action (0 when it was the newest)."""

    versions_sum: float = 0.0
    versions_max: int = 0
    updates_sum: float = 0.0
    updates_max: int = 0
    seconds_sum: float = 0.0
    seconds_max: float = 0.0
    count: int = 0

    def take(self) -> dict[str, float | None]:
        n = self.count
        out = {
            "policy_lag_versions_mean": self.versions_sum / n if n else None,
            "policy_lag_versions_max": float(self.versions_max) if n else None,
            "policy_lag_updates_mean": self.updates_sum / n if n else None,
            "policy_lag_updates_max": float(self.updates_max) if n else None,
            "policy_lag_s_mean": self.seconds_sum / n if n else None,
            "policy_lag_s_max": self.seconds_max if n else None,
        }
        self.__init__()
        return out


class LearnerCore:
    """One learner: ingest experience, decide whether to update, update, export."""

    VERSION_HISTORY = 4096

    def __init__(self, exp: Experiment, *, device: str | None = None, seed: int = 0) -> None:
        spec = exp.spec
        self.exp = exp
        self.learner = exp.agent.make_learner(spec.obs_spec, device=device)
        self.overlap = overlaps_branches(exp.learner.overlap_branches)
        """Whether the update's branches run side by side (``[learner] overlap_branches``;
        decided after the process set its torch threads)."""
        self.learner.overlap_branches(self.overlap)
        self.batch_size = int(exp.agent.config.batch_size)
        self.replay = Replay(
            exp.replay_capacity,
            frame_stack=spec.wire_frame_stack,
            n_rewards=len(spec.task_names),
            n_actors=max(exp.n_actors, 1),
            sensor_dim=spec.sensor_dim,
            action_dim=int(exp.agent.config.action_dim),
            balanced=exp.balanced,
            frames_per_transition=exp.learner.frames_per_transition,
            n_step=exp.n_step,
            seed=seed,
        )
        self.rate = RateLimiter(
            exp.updates_per_insert, exp.min_replay, exp.learner.credit_slack, tolerance=0.0
        )
        self.transitions_inserted = 0
        self.episodes = 0
        self.weights_version = 0
        self.control_version = 0
        self.lag = LagWindow()
        self._update_of_version: OrderedDict[int, int] = OrderedDict()
        self._published_at: OrderedDict[int, float] = OrderedDict()
        """Monotonic time each recent version was exported (this process's versions)."""
        self.last_losses = Figures()
        """The latest update's figures: its losses and Q means, with their families."""
        self.probe: Batch | None = None
        self._probe_seed = seed + 1

    def close(self) -> None:
        """End the update's branch thread; any later update runs its branches in turn."""
        self.learner.overlap_branches(False)

    # -- experience --------------------------------------------------------------------

    def ingest(self, batch: ExperienceBatch) -> Added:
        """Insert one batch that passed the entry check (the codec's and
        ``replay.check``), or that this process made itself (``services.inprocess``)."""
        added = self.replay.add(batch)
        self.transitions_inserted += added.transitions
        self.episodes += added.episodes
        self.rate.inserted(added.transitions)
        if added.transitions:
            self._note_lag(added.weights_version)
        return added

    def _note_lag(self, versions: np.ndarray) -> None:
        lag = self.weights_version - versions
        w = self.lag
        w.count += len(lag)
        w.versions_sum += float(lag.sum())
        w.versions_max = max(w.versions_max, int(lag.max()))
        now = self.learner.update_count
        then = np.asarray([self._update_of_version.get(int(v), 0) for v in versions.tolist()])
        upd = now - then
        w.updates_sum += float(upd.sum())
        w.updates_max = max(w.updates_max, int(upd.max()))
        clock = time.monotonic()
        for v, n in zip(*np.unique(versions, return_counts=True), strict=True):
            newer = self._published_at.get(int(v) + 1) if v < self.weights_version else None
            seconds = clock - newer if newer is not None else 0.0
            w.seconds_sum += seconds * int(n)
            w.seconds_max = max(w.seconds_max, seconds)

    # -- learning ----------------------------------------------------------------------
    def may_update(self) -> bool:
        return self.rate.may_update() and self.replay.can_sample(self.batch_size)

    def update(self) -> Figures:
        """Sample a minibatch, do one learner update, count it."""
        batch = self.replay.sample(self.batch_size)
        self.last_losses = self.learner.update(batch)
        self.rate.updated()
        return self.last_losses

    # -- health ------------------------------------------------------------------------
    def measure_health(self) -> dict[str, float]:
        """Network health on a fixed probe set of replay states (``agents/common/health.py``).

        The probe is drawn once, uniformly from its own generator (training batches are
        unchanged), when replay first holds ``PROBE_STATES`` transitions; {} before.
        """
        if self.probe is None:
            if len(self.replay) < PROBE_STATES:
                return {}
            rng = np.random.default_rng(self._probe_seed)
            self.probe = self.replay.sample(PROBE_STATES, rng=rng)
        return self.learner.health(self.probe)

    @property
    def update_count(self) -> int:
        return int(self.learner.update_count)

    @property
    def insert_limit(self) -> int:
        """The credit limit in lifetime totals (the rate limiter counts since replay start)."""
        return self.transitions_inserted - self.rate.inserts + self.rate.insert_limit

    @property
    def warm(self) -> bool:
        return len(self.replay) >= self.rate.min_size

    def next_weights(self) -> tuple[int, int, dict[str, np.ndarray]]:
        """A new weights version: (version, update count, acting arrays)."""
        self.weights_version += 1
        self.remember_version(self.weights_version, self.update_count)
        self._published_at[self.weights_version] = time.monotonic()
        while len(self._published_at) > self.VERSION_HISTORY:
            self._published_at.popitem(last=False)
        return self.weights_version, self.update_count, self.learner.export_weights()

    def current_weights(self) -> tuple[int, int, dict[str, np.ndarray]]:
        """The newest version again (after a clean restart: the same weights, same version)."""
        return (
            self.weights_version,
            self.current_weights_update_count,
            self.learner.export_weights(),
        )

    @property
    def current_weights_update_count(self) -> int:
        """The update count of the newest weights version (-1 if unknown)."""
        return self._update_of_version.get(self.weights_version, -1)

    def remember_version(self, version: int, update_count: int) -> None:
        self._update_of_version[version] = update_count
        while len(self._update_of_version) > self.VERSION_HISTORY:
            self._update_of_version.popitem(last=False)

    def exploration(self) -> tuple[tuple[float, ...], float | None]:
        """(σ per actor, ε) for the simulators now: eq 5.3 on the latest test scores and
        the ε schedule in global environment steps (agents' ``exploration``)."""
        ex = self.learner.exploration(self.transitions_inserted)
        return tuple(ex.sigma or ()), ex.epsilon

    # -- checkpoints -------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """Everything to resume, as tensors and plain values (``weights_only`` loadable)."""
        st = self.replay.stats
        return {
            "algorithm": self.exp.agent.algorithm,
            "learner": self.learner.state_dict(),
            "transitions_inserted": self.transitions_inserted,
            "episodes": self.episodes,
            "weights_version": self.weights_version,
            "weights_update_count": self.current_weights_update_count,
            "control_version": self.control_version,
            "rate_limiter": self.rate.state(),
            "replay_stats": dict(st.__dict__),
            "rng": {
                "torch": torch.get_rng_state(),
                "replay": _plain(self.replay.rng.bit_generator.state),
            },
        }

    def restore(self, state: dict[str, Any], replay: dict[str, np.ndarray] | None) -> None:
        """Resume from ``state``; with ``replay`` arrays also refill replay (and keep the
        rate limiter's counts, which belong to that replay)."""
        if state.get("algorithm") != self.exp.agent.algorithm:
            raise ValueError(
                f"checkpoint of {state.get('algorithm')!r}, experiment is "
                f"{self.exp.agent.algorithm!r}"
            )
        self.learner.load_state_dict(state["learner"])
        self.transitions_inserted = int(state["transitions_inserted"])
        self.episodes = int(state["episodes"])
        self.weights_version = int(state["weights_version"])
        self.remember_version(self.weights_version, int(state["weights_update_count"]))
        self.control_version = int(state["control_version"])
        self.replay.stats = ReplayStats(**state["replay_stats"])
        torch.set_rng_state(state["rng"]["torch"])
        self.replay.rng.bit_generator.state = state["rng"]["replay"]
        if replay is not None:
            self.replay.load_state_arrays(replay)
            self.rate.load_state(state["rate_limiter"])
            log.info("replay restored: %d transitions", len(self.replay))


def _plain(value: Any) -> Any:
    """numpy scalars inside RNG states as Python ints (``weights_only`` loadable)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.integer):
        return int(value)
    return value
