"""DDPG policy: μ(s) plus OU noise while exploring (§2.3.2)."""

from __future__ import annotations

import torch

from agents.common.acting import ContinuousPolicy
from agents.common.spec import ObsSpec
from agents.core import Decision, Observation
from agents.ddpg.config import DDPGConfig
from agents.ddpg.networks import DDPGActing


class DDPGPolicy(ContinuousPolicy[DDPGConfig, DDPGActing]):
    def __init__(
        self, config: DDPGConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        super().__init__(config, spec, lambda: DDPGActing(config, spec), device, config.ou_sigma)

    @torch.inference_mode()
    def act(self, obs: Observation, *, explore: bool, actor: int | None = None) -> Decision:
        self._check_actor(actor)
        image, sensors = self._obs(obs)
        return self._decide(self.network(image, sensors)[0], 0, explore)
