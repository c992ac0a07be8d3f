"""multi-DDPG policy: actors take turns, one per episode (§4.2, Algorithm 4.1)."""

from __future__ import annotations

import functools

import torch

from agents.common.acting import ContinuousPolicy
from agents.common.spec import ObsSpec
from agents.core import Decision, Observation
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.networks import MultiDDPGActing


class MultiDDPGPolicy(ContinuousPolicy[MultiDDPGConfig, MultiDDPGActing]):
    def __init__(
        self, config: MultiDDPGConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        build = functools.partial(MultiDDPGActing, config, spec)
        super().__init__(config, spec, build, device, config.ou_sigma)
        self.episodes = 0
        self.current = 0

    def begin_episode(self) -> None:
        """Next actor in turn (0, 1, …, G−1, 0, …) and a fresh OU process."""
        self.current = self.episodes % self.n_actors
        self.episodes += 1
        super().begin_episode()

    @torch.inference_mode()
    def act(self, obs: Observation, *, explore: bool, actor: int | None = None) -> Decision:
        """The episode's actor (or the forced ``actor``) acts."""
        self._check_actor(actor)
        g = self.current if actor is None else actor
        image, sensors = self._obs(obs)
        return self._decide(self.network(g, image, sensors)[0], g, explore)
