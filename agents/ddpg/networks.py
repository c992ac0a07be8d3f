"""DDPG networks (§3.5): the original CNN or the proposed mlpconv + global pooling net,
with the three parameter-sharing variants of §3.6.1.

- ``none``: actor and critic each have their own conv part;
- ``co_trained``: one conv part, updated by both the critic's and the actor's losses;
- ``critic_only``: one conv part, updated by the critic (the "leading network") only.

Which optimiser updates which part is decided in ``learning.parameter_owners``; the
networks only say which trunk each head reads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from agents.common.layers import (
    ActionCritic,
    FeatureTrunk,
    LearnerNetworks,
    Mlp,
    original_cnn_layers,
    output_init,
    proposed_layers,
)
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig


def make_trunk(config: DDPGConfig, spec: ObsSpec) -> FeatureTrunk:
    original = config.network == "original_cnn"
    layers = original_cnn_layers if original else proposed_layers
    return FeatureTrunk(
        frame_stack=spec.frame_stack,
        image=spec.image,
        sensor_dim=spec.sensor_dim,
        layers=layers(config.conv_channels),
        reduce="flatten" if original else config.pooling,
        sensor_fusion=config.sensor_fusion,
        sensor_scale=config.sensor_scale,
        perceptrons=config.mlpconv_perceptrons,
        pixel_offset=config.pixel_offset,
    )


def make_critic(config: DDPGConfig, spec: ObsSpec, in_dim: int) -> ActionCritic:
    """Q(s, a) → 1 on ``in_dim`` features; the action enters hidden layer
    ``critic_action_layer`` (Lillicrap's second; TD3's first)."""
    return ActionCritic(
        in_dim,
        config.action_dim,
        config.critic_hidden,
        1,
        action_layer=config.critic_action_layer,
        out_init=output_init(spec.image),
    )


class DDPGActing(nn.Module):
    """What a simulator runs: the actor's trunk and the actor, μ(s) = tanh(...) in [−1, 1]."""

    def __init__(self, config: DDPGConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.trunk = make_trunk(config, spec)
        self.actor = Mlp(
            self.trunk.out_dim, config.actor_hidden, config.action_dim, output_init(spec.image)
        )

    def action(self, features: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor(features))

    def forward(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor:
        return self.action(self.trunk(image, sensors))

    if TYPE_CHECKING:  # what calling the module (hooks included) returns

        def __call__(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor: ...


class DDPGNetworks(LearnerNetworks):
    """Actor side (``acting``) plus the critic, which reads ``acting.trunk`` when the conv
    part is shared and its own ``critic_trunk`` when ``sharing == "none"``."""

    acting: DDPGActing

    def __init__(self, config: DDPGConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.acting = DDPGActing(config, spec)
        self.critic_trunk = make_trunk(config, spec) if config.sharing == "none" else None
        trunk = self.acting.trunk if self.critic_trunk is None else self.critic_trunk
        self.critic = make_critic(config, spec, trunk.out_dim)
        self.shared = self.critic_trunk is None

    def critics(self) -> dict[str, ActionCritic]:
        """The critics the critic's optimiser owns, by attribute name (TD3 has two)."""
        return {"critic": self.critic}

    def critic_features(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor:
        trunk = self.acting.trunk if self.critic_trunk is None else self.critic_trunk
        return trunk(image, sensors)
