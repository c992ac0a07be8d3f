"""h-DDPG policy: the meta critic picks an actor ε-greedily every step (Algorithm 5.1),
the actor picks the action, OU noise of that actor's intensity σ_g explores (§5.3.3)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from agents.common.acting import (
    Decision,
    PolicyBase,
    add_noise,
    build_acting,
    check_epsilon,
    check_sigma,
    epsilon_greedy,
)
from agents.common.noise import OUNoise
from agents.common.spec import ObsSpec
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.networks import HDDPGActing


class HDDPGPolicy(PolicyBase):
    def __init__(
        self, config: HDDPGConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        network = build_acting(lambda: HDDPGActing(config, spec), config.seed)
        super().__init__(spec, network, device, config.seed)
        self.config = config
        self.n_actors = config.n_actors
        self.sigma = np.full(config.n_actors, config.ou_sigma_init)
        self.epsilon = config.epsilon_start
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
        """A fresh OU process ("Initialize random noise N", Algorithm 5.1)."""
        self.noise.reset()

    def set_exploration(
        self, sigma: Sequence[float] | None = None, epsilon: float | None = None
    ) -> None:
        """Per-actor OU σ (eq 5.3 values from the learner) and the meta critic's ε."""
        if sigma is not None:
            self.sigma = check_sigma(sigma, self.n_actors)
        if epsilon is not None:
            self.epsilon = check_epsilon(epsilon)

    @torch.inference_mode()
    def meta_q(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The meta critic's Q-values of the G actors in this state."""
        image, sensors = self._obs(obs)
        return self.network.meta_q(self.network.shared_maps(image), sensors)[0].cpu().numpy()

    @torch.inference_mode()
    def act(self, obs: Mapping[str, Any], *, explore: bool, actor: int | None = None) -> Decision:
        self._check_actor(actor)
        net = self.network
        image, sensors = self._obs(obs)
        maps = net.shared_maps(image)
        if actor is None:
            q = net.meta_q(maps, sensors)[0].cpu().numpy()
            g = epsilon_greedy(q, self.epsilon if explore else 0.0, self.rng)
        else:
            g = actor
        a = net.action(g, net.basic_features(maps, sensors))[0].cpu().numpy()
        noise = self.noise.sample(float(self.sigma[g])) if explore else np.zeros_like(a)
        action = add_noise(
            a, noise, units=self.config.noise_units, action_max=self.config.action_max
        )
        return Decision(action=action, actor=g)
