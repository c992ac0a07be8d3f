"""TD3 networks: DDPG's (§3.5 trunks, actor, the sharing variants of §3.6.1) plus the
twin critic Q2 (Fujimoto et al. §4.2), built like Q1 with its own initialisation and
reading the same features of s. Both critics are owned by the one critic optimiser
(``agents.ddpg.learning.parameter_owners`` asks ``critics()``), as in the paper's code."""

from __future__ import annotations

from agents.common.layers import ActionCritic
from agents.common.spec import ObsSpec
from agents.ddpg.networks import DDPGNetworks, make_critic
from agents.td3.config import TD3Config


class TD3Networks(DDPGNetworks):
    """``acting`` (trunk + actor, what simulators run), ``critic`` (Q1) and ``critic2``."""

    def __init__(self, config: TD3Config, spec: ObsSpec) -> None:
        super().__init__(config, spec)
        trunk = self.acting.trunk if self.critic_trunk is None else self.critic_trunk
        self.critic2 = make_critic(config, spec, trunk.out_dim)

    def critics(self) -> dict[str, ActionCritic]:
        return {"critic": self.critic, "critic2": self.critic2}
