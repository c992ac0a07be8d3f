"""The simulator side of experience: env steps in, ExperienceBatch messages out.

``ExperienceRecorder`` applies the frame-id rules of PROTOCOL.md §Frame ids so that a
simulator (ours or a user's) cannot get them wrong:

* every camera frame gets the next id of a per-simulator counter (0, 1, 2, ...) and is
  sent exactly once, in the same batch as the first transition that refers to it or
  an earlier one;
* the state s_t is the k ids ``stack`` (oldest first); at a reset it is the reset
  frame's id repeated k times, and ``next_stack`` is ``stack[1:] + [new frame id]``;
* an episode ends with a transition whose ``terminated`` or ``truncated`` is true; the
  next transition of that simulator is step 0 of a new episode id.

The recorder holds transitions until ``take()`` is called, then numbers the batch with
the next sequence number. It does no I/O: the simulator service publishes the bytes.
"""

from __future__ import annotations

import secrets
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from protocol.errors import ProtocolError
from protocol.keys import validate_name
from protocol.messages import ExperienceBatch


class ExperienceRecorder:
    """Collects one simulator's transitions into ExperienceBatch messages.

    ``frame_stack`` is k (0 for the image-free variant, whose observations have no
    ``"image"``). ``incarnation`` identifies this run of the simulator process; it is
    random by default so that a restarted simulator with the same id never has its new
    frames confused with the old ones.

    >>> rec = ExperienceRecorder("sim-0", frame_stack=0)
    >>> rec.begin_episode({"sensors": np.zeros(6)})
    >>> rec.record({"sensors": np.ones(6)}, action=[1.18, 1.18], actor=0,
    ...            rewards=[1.0], meta_reward=0.0, terminated=False, truncated=False)
    >>> batch = rec.take(); (batch.seq, len(batch))
    (0, 1)
    """

    def __init__(
        self,
        sim: str,
        frame_stack: int,
        *,
        incarnation: int | None = None,
        first_episode: int = 0,
    ) -> None:
        self.sim = validate_name(sim, "sim")
        if frame_stack < 0:
            raise ValueError(f"frame_stack must be >= 0, got {frame_stack}")
        self.frame_stack = frame_stack
        self.incarnation = secrets.randbits(63) if incarnation is None else int(incarnation)
        self.next_seq = 0
        self.next_frame_id = 0
        self.episode = first_episode - 1
        self.step = 0
        self._stack: list[int] | None = None
        self._sensors: np.ndarray | None = None
        self._episode_over = True
        self._frame_ids: list[int] = []
        self._frames: list[np.ndarray] = []
        self._rows: dict[str, list[Any]] = {name: [] for name in _ROW_FIELDS}

    @property
    def pending(self) -> int:
        """Transitions recorded and not yet taken."""
        return len(self._rows["step"])

    def begin_episode(self, observation: Mapping[str, np.ndarray]) -> None:
        """Start a new episode from the reset observation (``env.reset()``'s obs)."""
        frame_id = self._add_frame(observation)
        self._stack = [frame_id] * self.frame_stack
        self._sensors = np.asarray(observation["sensors"], dtype=np.float32).copy()
        self.episode += 1
        self.step = 0
        self._episode_over = False

    def record(
        self,
        next_observation: Mapping[str, np.ndarray],
        *,
        action: Sequence[float] | np.ndarray,
        actor: int,
        rewards: Sequence[float] | np.ndarray,
        meta_reward: float,
        terminated: bool,
        truncated: bool,
        event: str | None = None,
        weights_version: int = 0,
    ) -> None:
        """Record the transition from the current state to ``next_observation``.

        ``action`` is in thesis units (float32[2] in [-5, 5]); ``rewards`` the reward
        vector (``info["rewards"]``); ``weights_version`` the version of the weights that
        chose the action (0 before any weights arrived).
        """
        if self._episode_over or self._stack is None or self._sensors is None:
            raise ProtocolError(
                "ExperienceRecorder.record", "begin_episode() before the first step of an episode"
            )
        frame_id = self._add_frame(next_observation)
        next_stack = [*self._stack[1:], frame_id] if self.frame_stack else []
        next_sensors = np.asarray(next_observation["sensors"], dtype=np.float32).copy()
        row = self._rows
        row["stack"].append(self._stack)
        row["next_stack"].append(next_stack)
        row["sensors"].append(self._sensors)
        row["next_sensors"].append(next_sensors)
        row["action"].append(np.asarray(action, dtype=np.float32))
        row["actor"].append(int(actor))
        row["rewards"].append(np.asarray(rewards, dtype=np.float32))
        row["meta_reward"].append(float(meta_reward))
        row["terminated"].append(bool(terminated))
        row["truncated"].append(bool(truncated))
        row["event"].append(event)
        row["episode"].append(self.episode)
        row["step"].append(self.step)
        row["weights_version"].append(int(weights_version))
        self._stack, self._sensors = next_stack, next_sensors
        self.step += 1
        self._episode_over = bool(terminated or truncated)

    def take(self) -> ExperienceBatch | None:
        """The pending frames and transitions as the next batch, or None if nothing is pending."""
        if not self._frames and not self.pending:
            return None
        n, k = self.pending, self.frame_stack
        row = self._rows
        frames = np.stack(self._frames) if self._frames else np.zeros((0, 0, 0), dtype=np.uint8)
        sensor_dim = len(row["sensors"][0]) if n else 0
        reward_dim = len(row["rewards"][0]) if n else 0
        batch = ExperienceBatch(
            sim=self.sim,
            incarnation=self.incarnation,
            seq=self.next_seq,
            frame_ids=np.asarray(self._frame_ids, dtype=np.int64),
            frames=frames,
            stack=np.asarray(row["stack"], dtype=np.int64).reshape(n, k),
            next_stack=np.asarray(row["next_stack"], dtype=np.int64).reshape(n, k),
            sensors=np.asarray(row["sensors"], dtype=np.float32).reshape(n, sensor_dim),
            next_sensors=np.asarray(row["next_sensors"], dtype=np.float32).reshape(n, sensor_dim),
            action=np.asarray(row["action"], dtype=np.float32).reshape(n, -1 if n else 2),
            actor=np.asarray(row["actor"], dtype=np.int64),
            rewards=np.asarray(row["rewards"], dtype=np.float32).reshape(n, reward_dim),
            meta_reward=np.asarray(row["meta_reward"], dtype=np.float32),
            terminated=np.asarray(row["terminated"], dtype=bool),
            truncated=np.asarray(row["truncated"], dtype=bool),
            event=tuple(row["event"]),
            episode=np.asarray(row["episode"], dtype=np.int64),
            step=np.asarray(row["step"], dtype=np.int64),
            weights_version=np.asarray(row["weights_version"], dtype=np.int64),
        )
        self.next_seq += 1  # (the batch is checked when it is encoded)
        self._frame_ids, self._frames = [], []
        self._rows = {name: [] for name in _ROW_FIELDS}
        return batch

    def _add_frame(self, observation: Mapping[str, np.ndarray]) -> int:
        if not self.frame_stack:
            return -1
        if "image" not in observation:
            raise ProtocolError("observation.image", f"a ({self.frame_stack}, H, W) uint8 stack")
        image = np.asarray(observation["image"])
        if image.ndim != 3 or image.shape[0] != self.frame_stack or image.dtype != np.uint8:
            raise ProtocolError(
                "observation.image",
                f"a ({self.frame_stack}, H, W) uint8 stack",
                f"{image.dtype} {image.shape}",
            )
        frame_id = self.next_frame_id
        self.next_frame_id += 1
        self._frame_ids.append(frame_id)
        self._frames.append(image[-1].copy())  # the newest frame is the last (CONTRACTS.md)
        return frame_id


_ROW_FIELDS = (
    "stack", "next_stack", "sensors", "next_sensors", "action", "actor", "rewards",
    "meta_reward", "terminated", "truncated", "event", "episode", "step", "weights_version",
)  # fmt: skip
