"""multi-DDPG networks (§4.4): a shared conv part (mlpconv 32×8×8/4, conv 64×4×4/2,
mlpconv 64×3×3/1, global average pooling, + sensors), one critic FC 400-300 with G
outputs, and G actors FC 300-200 evaluated as one grouped computation."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from agents.common.layers import (
    ActionCritic,
    FeatureTrunk,
    GroupedMlp,
    LearnerNetworks,
    multi_ddpg_layers,
    output_init,
)
from agents.common.spec import ObsSpec
from agents.multi_ddpg.config import MultiDDPGConfig


class MultiDDPGActing(nn.Module):
    """What a simulator runs: the shared conv part and the G actors."""

    def __init__(self, config: MultiDDPGConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.trunk = FeatureTrunk(
            frame_stack=spec.frame_stack,
            image=spec.image,
            sensor_dim=spec.sensor_dim,
            layers=multi_ddpg_layers(config.conv_channels),
            reduce=config.pooling,
            sensor_fusion=config.sensor_fusion,
            sensor_scale=config.sensor_scale,
            perceptrons=config.mlpconv_perceptrons,
            pixel_offset=config.pixel_offset,
        )
        self.actors = GroupedMlp(
            config.n_actors,
            self.trunk.out_dim,
            config.actor_hidden,
            config.action_dim,
            output_init(spec.image),
        )

    def all_actions(self, features: torch.Tensor) -> torch.Tensor:
        """π_g(s) for every g: (G, B, A) in [−1, 1]."""
        return torch.tanh(self.actors(features))

    def action(self, g: int, features: torch.Tensor) -> torch.Tensor:
        """π_g(s): (B, A) in [−1, 1]."""
        return torch.tanh(self.actors.forward_one(g, features))

    def forward(self, g: int, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor:
        return self.action(g, self.trunk(image, sensors))

    if TYPE_CHECKING:  # what calling the module (hooks included) returns

        def __call__(
            self, g: int, image: torch.Tensor | None, sensors: torch.Tensor
        ) -> torch.Tensor: ...


class MultiDDPGNetworks(LearnerNetworks):
    """Acting part plus the critic Q(s, a) → (Q_1 … Q_G).

    The action enters the critic's second layer (Lillicrap et al.; §4 does not say, and
    §5.5's basic critic — "adapted from multi-DDPG" — takes it there).
    """

    acting: MultiDDPGActing

    def __init__(self, config: MultiDDPGConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.acting = MultiDDPGActing(config, spec)
        self.critic = ActionCritic(
            self.acting.trunk.out_dim,
            config.action_dim,
            config.critic_hidden,
            config.n_actors,
            action_layer=config.critic_action_layer,
            out_init=output_init(spec.image),
        )
