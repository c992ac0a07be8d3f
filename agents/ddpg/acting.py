"""DDPG policy: μ(s) plus OU noise while exploring (§2.3.2)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from agents.common.acting import Decision, PolicyBase, add_noise, build_acting, check_sigma
from agents.common.noise import OUNoise
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig
from agents.ddpg.networks import DDPGActing


class DDPGPolicy(PolicyBase):
    def __init__(
        self, config: DDPGConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        network = build_acting(lambda: DDPGActing(config, spec), config.seed)
        super().__init__(spec, network, device, config.seed)
        self.config = config
        self.sigma = config.ou_sigma
        self.noise = OUNoise(
            config.action_dim,
            theta=config.ou_theta,
            mu=config.ou_mu,
            dt=config.ou_dt,
            rng=self.rng,
        )

    def _noises(self) -> list[OUNoise]:
        return [self.noise]

    def begin_episode(self) -> None:
        """Restart the OU process (a fresh noise process per episode, Lillicrap's Algorithm 1)."""
        self.noise.reset()

    def set_exploration(
        self, sigma: Sequence[float] | None = None, epsilon: float | None = None
    ) -> None:
        """Set the OU σ (one value); ``epsilon`` does not apply to DDPG and is ignored."""
        if sigma is not None:
            self.sigma = float(check_sigma(sigma, 1)[0])

    @torch.inference_mode()
    def act(self, obs: Mapping[str, Any], *, explore: bool, actor: int | None = None) -> Decision:
        self._check_actor(actor)
        image, sensors = self._obs(obs)
        a = self.network(image, sensors)[0].cpu().numpy()
        noise = self.noise.sample(self.sigma) if explore else np.zeros_like(a)
        action = add_noise(
            a, noise, units=self.config.noise_units, action_max=self.config.action_max
        )
        return Decision(action=action, actor=0)
