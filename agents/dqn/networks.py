"""DQN's network (Mnih et al. 2015) on 64×64 frames: conv 32×8×8/4, conv 64×4×4/2,
conv 64×3×3/1, flatten (64·4·4 = 1024) + sensors, FC 512, one Q-value per fixed skill."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from agents.common.layers import (
    FeatureTrunk,
    LearnerNetworks,
    Mlp,
    original_cnn_layers,
    output_init,
)
from agents.common.spec import ObsSpec
from agents.dqn.config import FIXED_ACTIONS, DQNConfig


class DQNActing(nn.Module):
    def __init__(self, config: DQNConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.trunk = FeatureTrunk(
            frame_stack=spec.frame_stack,
            image=spec.image,
            sensor_dim=spec.sensor_dim,
            layers=original_cnn_layers(config.conv_channels),
            reduce="flatten",
            sensor_fusion=config.sensor_fusion,
            sensor_scale=config.sensor_scale,
        )
        self.q = Mlp(self.trunk.out_dim, config.hidden, len(FIXED_ACTIONS), output_init(spec.image))

    def forward(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor:
        """Q(s, ·): (B, 4)."""
        return self.q(self.trunk(image, sensors))

    if TYPE_CHECKING:  # what calling the module (hooks included) returns

        def __call__(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor: ...


class DQNNetworks(LearnerNetworks):
    """The learner's view: the Q-network is all there is to act with."""

    acting: DQNActing

    def __init__(self, config: DQNConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.acting = DQNActing(config, spec)
