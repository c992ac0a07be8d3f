"""DDPG settings. Defaults: Lillicrap et al.'s hyper-parameters as the thesis uses them
(§3.5: "we use all the hyper-parameters proposed by Lillicrap et al."), and the proposed
network with the sharing variant the thesis keeps after §3.6.1 (critic-only updates of
the shared conv part) and sensor fusion (§3.6.2). The replay, update-rate, sensor-scale,
action and OU θ/μ/dt settings are ``agents.common.config``'s (Lillicrap's too); OU σ 0.2
is Lillicrap's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents.common import checks
from agents.common.config import ContinuousActionConfig

Network = Literal["proposed", "original_cnn"]
Sharing = Literal["critic_only", "co_trained", "none"]


@dataclass(frozen=True)
class DDPGConfig(ContinuousActionConfig):
    """One DDPG agent: one actor, one critic.

    ``reward`` picks what the agent learns from: ``"task"`` = one basic task's reward,
    ``rewards[:, task_index]`` (§3); ``"meta"`` = the compound reward ``meta_reward`` —
    the single-actor DDPG baseline of Table 5-2.
    """

    network: Network = "proposed"
    pooling: Literal["avg", "max"] = "avg"
    sharing: Sharing = "critic_only"
    sensor_fusion: bool = True
    conv_channels: tuple[int, int, int] = (32, 64, 64)
    mlpconv_perceptrons: int = 2
    critic_hidden: tuple[int, ...] = (400, 300)
    actor_hidden: tuple[int, ...] = (400, 300)
    critic_action_layer: int = 1
    critic_lr: float = 1e-3
    actor_lr: float = 1e-4
    critic_l2: float = 1e-2
    actor_l2: float = 0.0
    gamma: float = 0.99
    tau: float = 1e-3
    ou_sigma: float = 0.2
    reward: Literal["task", "meta"] = "task"
    task_index: int = 0

    n_actors = 1
    balanced = False

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive(self, "critic_lr", "actor_lr", "tau")
        checks.non_negative(self, "critic_l2", "actor_l2", "ou_sigma", "mlpconv_perceptrons")
        checks.non_negative(self, "task_index")
        checks.unit_interval(self, "gamma", "tau")
        checks.layer_sizes(self, "critic_hidden", "actor_hidden", "conv_channels")
        checks.action_layer(self, "critic_action_layer", "critic_hidden")
