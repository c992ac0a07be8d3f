"""h-DDPG policy: the meta critic picks an actor ε-greedily every step (Algorithm 5.1;
``meta_explore_hold`` > 1 keeps an exploratory pick that many steps), the actor picks the
action, OU noise of that actor's intensity σ_g explores (§5.3.3)."""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt
import torch

from agents.common.acting import ContinuousPolicy, HeldEpsilonGreedy
from agents.common.spec import ObsSpec
from agents.core import Decision, Observation
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.networks import HDDPGActing


class HDDPGPolicy(ContinuousPolicy[HDDPGConfig, HDDPGActing]):
    def __init__(
        self, config: HDDPGConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        build = functools.partial(HDDPGActing, config, spec)
        super().__init__(config, spec, build, device, config.ou_sigma_init)
        self.epsilon = config.epsilon_start
        self.choice = HeldEpsilonGreedy(
            config.meta_explore_hold,
            zeta=config.meta_explore_zeta,
            switch_margin=config.meta_switch_margin,
        )

    def begin_episode(self) -> None:
        super().begin_episode()
        self.choice.reset()

    def _set_epsilon(self, epsilon: float) -> None:
        """The meta critic's ε of its ε-greedy actor choice."""
        self.epsilon = epsilon

    @torch.inference_mode()
    def meta_q(self, obs: Observation) -> npt.NDArray[np.float32]:
        """The meta critic's Q-values of the G actors in this state."""
        image, sensors = self._obs(obs)
        q: npt.NDArray[np.float32] = (
            self.network.meta_q(self.network.shared_maps(image), sensors)[0].cpu().numpy()
        )
        return q

    @torch.inference_mode()
    def act(self, obs: Observation, *, explore: bool, actor: int | None = None) -> Decision:
        """Meta critic's ε-greedy (greedy when not exploring) actor, or the forced ``actor``."""
        self._check_actor(actor)
        net = self.network
        image, sensors = self._obs(obs)
        maps = net.shared_maps(image)
        q = None
        if actor is None:
            q = net.meta_q(maps, sensors)[0].cpu().numpy()
            actor = self.choice.choose(q, self.epsilon if explore else 0.0, self.rng)
        features = net.basic_features(maps, sensors)
        return self._decide(net.action(actor, features)[0], actor, explore, values=q)
