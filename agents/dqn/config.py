"""DQN settings: "the hyper-parameters and network architecture proposed in [the]
original paper" (§5.8), i.e. Mnih et al. 2015 (Nature), adapted to this problem.

Kept from the paper: RMSProp lr 0.00025 with decay 0.95 and ε 0.01 (centred), γ 0.99,
minibatch 32, error clipping (Huber loss, δ = 1), one update every 4 steps, ε-greedy
1 → 0.1, a replay of 1 000 000, hard target copies, the 3-conv + FC 512 network.
Adapted: the durations, scaled by 1/10 to a problem of at most 5000 × 50 steps instead
of 50 M frames — ε annealed over 100 000 steps (paper: 1 M frames), replay start
5 000 (50 000), target copy every 1 000 updates (10 000); the input is 64×64 with the
sensors concatenated after the flattened convs (§5.5's fusion) instead of 84×84 Atari.
The sensor scales and the seed are ``agents.common.config``'s; the minibatch, replay
start and update rate are Mnih's, re-declared below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from agents.common import checks
from agents.common.config import OffPolicyConfig

FIXED_ACTIONS = np.array(
    [[1.18, 1.18], [-1.18, -1.18], [-0.29, 0.89], [0.89, -0.29]], dtype=np.float32
)
"""§5.8's four skills in thesis units: forward, backward, turn left, turn right."""


@dataclass(frozen=True)
class DQNConfig(OffPolicyConfig):
    conv_channels: tuple[int, int, int] = (32, 64, 64)
    hidden: tuple[int, ...] = (512,)
    sensor_fusion: bool = True
    lr: float = 0.00025
    rmsprop_decay: float = 0.95
    rmsprop_eps: float = 0.01
    gamma: float = 0.99
    loss: Literal["huber", "mse"] = "huber"
    l2: float = 0.0
    batch_size: int = 32
    target_update_period: int = 1_000
    epsilon_start: float = 1.0
    epsilon_end: float = 0.1
    epsilon_anneal_steps: int = 100_000
    reward: Literal["meta", "task"] = "meta"
    task_index: int = 0
    learning_starts: int = 5_000
    updates_per_step: float = 0.25

    n_actors = len(FIXED_ACTIONS)
    action_dim = 2
    balanced = False

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive(self, "lr", "rmsprop_eps", "target_update_period")
        checks.non_negative(self, "l2", "epsilon_anneal_steps", "task_index")
        checks.unit_interval(self, "gamma", "rmsprop_decay", "epsilon_start", "epsilon_end")
        checks.layer_sizes(self, "hidden", "conv_channels")
