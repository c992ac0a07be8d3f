"""A minibatch of transitions as numpy arrays (what replay hands the learner), and its
tensor form on the learner's device.

Thesis units throughout: ``action`` in [-5, 5]. ``rewards`` is the reward vector over
the env's task set (every executed action scored by every task, §4.2); ``meta_reward``
the compound reward (§5.3.1). ``terminated`` and ``truncated`` are kept apart because
only a true terminal cuts the bootstrap; a truncated transition bootstraps γ·Q'.

``n_step`` (``NStep``) is what an n-step target needs beyond one transition: the meta
rewards of up to n steps of the same episode from s_t on, and the state it bootstraps
from. Replay adds it when built with ``n_step > 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic

import numpy as np
import torch

from agents.common.spec import ObsSpec
from hddpg.errors import HddpgError
from hddpg.transitions import A, TransitionColumns


class BatchError(HddpgError, ValueError):
    """A batch's arrays have the wrong shape or dtype for the learner's spec."""


@dataclass(frozen=True, eq=False)
class NStep(Generic[A]):
    """Up to n steps of each transition's episode, for an n-step target.

    ``meta_rewards`` float32 ``(B, n)``: r_m of steps t .. t+n−1, zero past ``steps``;
    ``steps`` int64 ``(B,)``: how many of them there are (1..n: fewer where the episode
    ended, or its next steps are not held); ``terminated`` bool ``(B,)``: whether the last
    of them was a true terminal; ``next_image`` / ``next_sensors``: the state after the
    last of them, s_t+steps, as ``TransitionColumns`` holds states.
    """

    meta_rewards: A
    steps: A
    terminated: A
    next_image: A | None
    next_sensors: A


@dataclass(frozen=True)
class Batch(TransitionColumns[np.ndarray]):
    """B transitions (``hddpg.transitions.TransitionColumns``: the columns, their dtypes and
    shapes) as numpy arrays. Images are uint8 ``(B, k, 64, 64)`` or None in the image-free
    variant."""

    n_step: NStep[np.ndarray] | None = field(default=None, repr=False, compare=False)
    checked: bool = field(default=False, repr=False, compare=False)
    """Whether its maker vouches for every shape and dtype, so that ``check`` need not
    run: replay's minibatches are made of its own arrays, whose widths the learner's
    entry check held every stored batch to and ``services.config.check_fits`` held the
    learner to."""

    def check(self, spec: ObsSpec, *, action_dim: int, n_rewards: int | None) -> None:
        """Raise ``BatchError`` naming the first field whose shape or dtype is wrong.

        ``n_rewards`` None accepts a reward vector of any width (single-task learners
        pick one column of it).
        """
        b = len(self)
        if b < 1:
            raise BatchError("batch: empty")
        if n_rewards is None:
            width = self.rewards.shape[1] if getattr(self.rewards, "ndim", 0) == 2 else 0
            n_rewards = max(int(width), 1)
        expected: dict[str, tuple[tuple[int, ...], type]] = {
            "sensors": ((b, spec.sensor_dim), np.float32),
            "next_sensors": ((b, spec.sensor_dim), np.float32),
            "action": ((b, action_dim), np.float32),
            "actor": ((b,), np.int64),
            "rewards": ((b, n_rewards), np.float32),
            "meta_reward": ((b,), np.float32),
            "terminated": ((b,), np.bool_),
            "truncated": ((b,), np.bool_),
        }
        if spec.image:
            expected["image"] = ((b, *spec.image_shape), np.uint8)
            expected["next_image"] = ((b, *spec.image_shape), np.uint8)
        _check_columns(self, expected, "batch")
        if not spec.image and (self.image is not None or self.next_image is not None):
            raise BatchError("batch.image: expected None for an image-free spec")
        if self.n_step is not None:
            self._check_n_step(spec, b)

    def _check_n_step(self, spec: ObsSpec, b: int) -> None:
        ns = self.n_step
        assert ns is not None
        n = ns.meta_rewards.shape[1] if getattr(ns.meta_rewards, "ndim", 0) == 2 else 0
        expected: dict[str, tuple[tuple[int, ...], type]] = {
            "meta_rewards": ((b, max(n, 1)), np.float32),
            "steps": ((b,), np.int64),
            "terminated": ((b,), np.bool_),
            "next_sensors": ((b, spec.sensor_dim), np.float32),
        }
        if spec.image:
            expected["next_image"] = ((b, *spec.image_shape), np.uint8)
        _check_columns(ns, expected, "batch.n_step")
        if bool((ns.steps < 1).any()) or bool((ns.steps > n).any()):
            raise BatchError(f"batch.n_step.steps: expected values in 1..{n}")

    def to_tensors(self, device: torch.device) -> TensorBatch:
        """Move to ``device`` (images stay uint8; networks scale them once, inside)."""

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a)).to(device, non_blocking=True)

        def images(a: np.ndarray | None) -> torch.Tensor | None:
            return None if a is None else t(a)

        return TensorBatch(
            image=images(self.image),
            sensors=t(self.sensors),
            action=t(self.action),
            actor=t(self.actor),
            rewards=t(self.rewards),
            meta_reward=t(self.meta_reward),
            next_image=images(self.next_image),
            next_sensors=t(self.next_sensors),
            terminated=t(self.terminated),
            truncated=t(self.truncated),
            n_step=None
            if (ns := self.n_step) is None
            else NStep(
                meta_rewards=t(ns.meta_rewards),
                steps=t(ns.steps),
                terminated=t(ns.terminated),
                next_image=images(ns.next_image),
                next_sensors=t(ns.next_sensors),
            ),
        )


def _check_columns(
    columns: object, expected: dict[str, tuple[tuple[int, ...], type]], where: str
) -> None:
    """``BatchError`` naming the first of ``expected``'s arrays of the wrong shape or dtype."""
    for name, (shape, dtype) in expected.items():
        arr = getattr(columns, name)
        if not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype != dtype:
            got = f"{arr.dtype} {arr.shape}" if isinstance(arr, np.ndarray) else repr(arr)
            raise BatchError(f"{where}.{name}: expected {np.dtype(dtype)} {shape}, got {got}")


@dataclass(frozen=True)
class TensorBatch(TransitionColumns[torch.Tensor]):
    """``Batch`` on the learner's device; same fields, torch tensors."""

    n_step: NStep[torch.Tensor] | None = None
