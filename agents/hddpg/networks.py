"""h-DDPG networks (§5.1, §5.5).

- shared conv part: conv 32×8×8/4, conv 64×4×4/2, conv 64×3×3/1 — updated by the meta
  critic only (§5.2);
- meta critic: the last conv's maps flattened (every pixel counts, §5.1) + sensors →
  FC 512 → FC 256 → G Q-values, one per actor;
- basic critic: its own mlpconv on the shared maps → global pooling → + sensors →
  FC 300 → (action enters) FC 300 → G outputs;
- actors: FC 200 → FC 150 → 2 on the basic critic's pooled features + sensors, G of
  them as one grouped computation.

§5.5 says the mlpconv "takes the shared feature maps from the earlier convolutional
layers", §5.1 that it is applied "on the feature maps of the last convolutional layer":
by default it reads the third conv's 4×4 maps (``basic_mlpconv_input = "conv3"``) with
a 3×3 kernel as in §3.5; ``"conv2"`` reads the second conv's 6×6 maps instead.
"""

from __future__ import annotations

import torch
from torch import nn

from agents.common.layers import (
    ActionCritic,
    ConvStack,
    GroupedMlp,
    LearnerNetworks,
    Mlp,
    MlpConv,
    SensorScale,
    channels_last,
    flatten_maps,
    global_pool,
    he_init_,
    image_to_float,
    original_cnn_layers,
    output_init,
)
from agents.common.spec import ObsSpec
from agents.hddpg.config import HDDPGConfig


class HDDPGActing(nn.Module):
    """What a simulator runs: shared conv, meta critic (to choose the actor), the basic
    critic's mlpconv (the actors' features) and the G actors."""

    def __init__(self, config: HDDPGConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.pooling = config.pooling
        self.pixel_offset = config.pixel_offset
        self.sensors = SensorScale(config.sensor_scale)
        self.image = spec.image
        init = output_init(spec.image)
        self.shared_conv: ConvStack | None = None
        self.basic_mlpconv: MlpConv | None = None
        if spec.image:
            self.shared_conv = ConvStack(
                spec.frame_stack, original_cnn_layers(config.conv_channels)
            )
            c3, size3 = self.shared_conv.out_channels, self.shared_conv.out_size
            self.mlpconv_reads = 2 if config.basic_mlpconv_input == "conv3" else 1
            in_ch = config.conv_channels[self.mlpconv_reads]
            self.basic_mlpconv = channels_last(
                MlpConv(
                    in_ch,
                    config.conv_channels[2],
                    config.basic_mlpconv_kernel,
                    1,
                    config.mlpconv_perceptrons,
                )
            )
            meta_in = c3 * size3 * size3 + spec.sensor_dim
            basic_in = config.conv_channels[2] + spec.sensor_dim
        else:
            meta_in = basic_in = spec.sensor_dim
        self.meta_critic = Mlp(meta_in, config.meta_hidden, config.n_actors, init)
        if config.meta_init == "he":  # the meta level: shared convs and the meta FC layers
            convs: list[nn.Conv2d] = []
            if self.shared_conv is not None:  # plain convs all (original_cnn_layers)
                convs = [m for m in self.shared_conv.layers if isinstance(m, nn.Conv2d)]
            he_init_([*convs, *self.meta_critic.layers[:-1]])
        self.actors = GroupedMlp(
            config.n_actors, basic_in, config.actor_hidden, config.action_dim, init
        )
        self.basic_dim = basic_in

    def shared_maps(self, image: torch.Tensor | None) -> list[torch.Tensor]:
        """The shared conv part's maps after each layer ([] in the image-free variant)."""
        if self.shared_conv is None:
            return []
        x = image_to_float(image, self.pixel_offset)
        maps = []
        for layer in self.shared_conv.layers:
            x = torch.relu_(layer(x))
            maps.append(x)
        return maps

    def meta_q(self, maps: list[torch.Tensor], sensors: torch.Tensor) -> torch.Tensor:
        """Q_m(s, g) for every actor g: (B, G)."""
        s = self.sensors(sensors)
        x = torch.cat([flatten_maps(maps[-1]), s], dim=1) if maps else s
        return self.meta_critic(x)

    def basic_features(self, maps: list[torch.Tensor], sensors: torch.Tensor) -> torch.Tensor:
        """The basic level's state features: pooled mlpconv maps + sensors (B, F)."""
        s = self.sensors(sensors)
        if not maps or self.basic_mlpconv is None:  # image-free: sensors only
            return s
        pooled = global_pool(self.basic_mlpconv(maps[self.mlpconv_reads]), self.pooling)
        return torch.cat([pooled, s], dim=1)

    def all_actions(self, features: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actors(features))

    def action(self, g: int, features: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actors.forward_one(g, features))


class HDDPGNetworks(LearnerNetworks):
    """Acting part plus the basic critic Q_b(s, a) → (Q_b1 … Q_bG)."""

    acting: HDDPGActing

    def __init__(self, config: HDDPGConfig, spec: ObsSpec) -> None:
        super().__init__()
        self.acting = HDDPGActing(config, spec)
        self.basic_critic = ActionCritic(
            self.acting.basic_dim,
            config.action_dim,
            config.basic_critic_hidden,
            config.n_actors,
            action_layer=config.basic_action_layer,
            out_init=output_init(spec.image),
        )
