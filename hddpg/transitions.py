"""The columns of a run of transitions (s_t, a_t, r_t, s_t+1): one list of names for every
layer that holds transitions as arrays.

``protocol.reassembly.Transitions`` (what a receiver rebuilds from ExperienceBatch
messages), ``agents.common.batch.Batch`` (a minibatch the learner updates from) and its
tensor form ``TensorBatch`` are all ``TransitionColumns``: the same ten names, dtypes and
meanings, over numpy arrays or torch tensors. Here, at the bottom of the house, so that
``protocol/`` and ``agents/`` share them without importing each other. (The wire message
``protocol.messages.ExperienceBatch`` names its arrays the same but keeps its own field
order, which is the wire's.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar


class Shaped(Protocol):
    """An array or a tensor: all a column needs to say how many transitions it holds."""

    @property
    def shape(self) -> tuple[int, ...]: ...


A = TypeVar("A", bound=Shaped)


@dataclass(frozen=True, eq=False)
class TransitionColumns(Generic[A]):
    """B transitions, one array per column, row i of each being transition i.

    ``image`` / ``next_image``: uint8 ``(B, k, H, W)`` stacks of s_t / s_t+1, oldest frame
    first, or None in the image-free variant; ``sensors`` / ``next_sensors`` float32
    ``(B, S)``; ``action`` float32 ``(B, A)`` in thesis units ([−5, 5]); ``actor`` int64
    ``(B,)``, which actor chose the action (DQN: the skill index); ``rewards`` float32
    ``(B, G)``, the reward vector over the env's task set (§4.2); ``meta_reward`` float32
    ``(B,)``, the compound reward (§5.3.1); ``terminated`` / ``truncated`` bool ``(B,)``,
    kept apart because only a true terminal cuts the bootstrap.
    """

    image: A | None
    sensors: A
    action: A
    actor: A
    rewards: A
    meta_reward: A
    next_image: A | None
    next_sensors: A
    terminated: A
    truncated: A

    def __len__(self) -> int:
        return int(self.sensors.shape[0])
