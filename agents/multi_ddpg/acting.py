"""multi-DDPG policy: actors take turns, one per episode (§4.2, Algorithm 4.1)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from agents.common.acting import Decision, PolicyBase, add_noise, build_acting, check_sigma
from agents.common.noise import OUNoise
from agents.common.spec import ObsSpec
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.networks import MultiDDPGActing


class MultiDDPGPolicy(PolicyBase):
    def __init__(
        self, config: MultiDDPGConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        network = build_acting(lambda: MultiDDPGActing(config, spec), config.seed)
        super().__init__(spec, network, device, config.seed)
        self.config = config
        self.n_actors = config.n_actors
        self.sigma = np.full(config.n_actors, config.ou_sigma)
        self.noise = OUNoise(
            config.action_dim,
            theta=config.ou_theta,
            mu=config.ou_mu,
            dt=config.ou_dt,
            rng=self.rng,
        )
        self.episodes = 0
        self.current = 0

    def _noises(self) -> list[OUNoise]:
        return [self.noise]

    def begin_episode(self) -> None:
        """Next actor in turn (0, 1, …, G−1, 0, …) and a fresh OU process."""
        self.current = self.episodes % self.n_actors
        self.episodes += 1
        self.noise.reset()

    def set_exploration(
        self, sigma: Sequence[float] | None = None, epsilon: float | None = None
    ) -> None:
        """Per-actor OU σ (G values or one); ``epsilon`` does not apply and is ignored."""
        if sigma is not None:
            self.sigma = check_sigma(sigma, self.n_actors)

    @torch.inference_mode()
    def act(self, obs: Mapping[str, Any], *, explore: bool, actor: int | None = None) -> Decision:
        self._check_actor(actor)
        g = self.current if actor is None else actor
        image, sensors = self._obs(obs)
        a = self.network(g, image, sensors)[0].cpu().numpy()
        noise = self.noise.sample(float(self.sigma[g])) if explore else np.zeros_like(a)
        action = add_noise(
            a, noise, units=self.config.noise_units, action_max=self.config.action_max
        )
        return Decision(action=action, actor=g)
