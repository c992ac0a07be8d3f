"""multi-DDPG settings; defaults are Table 4-1 and the networks of §4.4."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents.common import checks
from agents.common.config import ContinuousActionConfig


@dataclass(frozen=True)
class MultiDDPGConfig(ContinuousActionConfig):
    """G actors (one per basic task, in the env's ``task_names`` order) and one critic.

    Table 4-1: critic lr 0.001, γ 0.9, actors lr 0.0001, l2 0.01, M 64, OU σ 0.12,
    E_max 5000, S_max 100, φ 0.001. OU θ is Lillicrap's 0.15 (the thesis gives none);
    it, the replay, update-rate, sensor-scale and action settings are
    ``agents.common.config``'s.

    ``target_actor``: ``"iterative"`` is §4.2's one target actor g* chosen in turn for all
    heads; ``"own"`` (an ablation, not the thesis) bootstraps head g with actor g.

    ``conv_lr`` (default None: the critic's lr, as Table 4-1 has it) gives the shared conv
    stack its own Adam learning rate inside the critic's optimiser. Adam moves each weight
    by about one learning rate per step whatever its gradient, and with the camera the
    conv's conv2 died at the critic's 0.001 even with decoupled L2 and centred pixels; at
    1e-4 it stayed alive, same seed (docs/REPRODUCTION.md). The camera configs set 1e-4.
    """

    n_actors: int = 3
    conv_channels: tuple[int, int, int] = (32, 64, 64)
    mlpconv_perceptrons: int = 2
    pooling: Literal["avg", "max"] = "avg"
    sensor_fusion: bool = True
    critic_hidden: tuple[int, ...] = (400, 300)
    actor_hidden: tuple[int, ...] = (300, 200)
    critic_action_layer: int = 1
    critic_lr: float = 1e-3
    actor_lr: float = 1e-4
    conv_lr: float | None = None
    critic_l2: float = 0.01
    actor_l2: float = 0.0
    gamma: float = 0.9
    tau: float = 0.001
    balanced: bool = False
    actor_lr_annealing: bool = False
    actor_lr_min: float = 1e-5
    target_actor: Literal["iterative", "own"] = "iterative"
    ou_sigma: float = 0.12
    max_episodes: int = 5000
    max_episode_steps: int = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive(self, "n_actors", "critic_lr", "actor_lr", "tau", "actor_lr_min")
        checks.positive(self, "max_episodes", "max_episode_steps")
        checks.non_negative(self, "critic_l2", "actor_l2", "ou_sigma", "mlpconv_perceptrons")
        if self.conv_lr is not None:
            checks.positive(self, "conv_lr")
        checks.unit_interval(self, "gamma", "tau")
        checks.layer_sizes(self, "critic_hidden", "actor_hidden", "conv_channels")
        checks.action_layer(self, "critic_action_layer", "critic_hidden")
