"""DQN policy: ε-greedy over the four fixed skills; ``Decision.actor`` is the skill index."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from agents.common.acting import PolicyBase, check_epsilon, epsilon_greedy
from agents.common.spec import ObsSpec
from agents.core import Decision, Observation
from agents.dqn.config import FIXED_ACTIONS, DQNConfig
from agents.dqn.networks import DQNActing


class DQNPolicy(PolicyBase[DQNConfig, DQNActing]):
    def __init__(
        self, config: DQNConfig, spec: ObsSpec, device: str | torch.device | None = "cpu"
    ) -> None:
        super().__init__(config, spec, lambda: DQNActing(config, spec), device)
        self.epsilon = config.epsilon_start

    def begin_episode(self) -> None:
        """Nothing to reset: DQN's exploration has no state."""

    def set_exploration(
        self, sigma: Sequence[float] | None = None, epsilon: float | None = None
    ) -> None:
        """Set ε; ``sigma`` (OU noise) does not apply to DQN and is ignored."""
        if epsilon is not None:
            self.epsilon = check_epsilon(epsilon)

    @torch.inference_mode()
    def act(self, obs: Observation, *, explore: bool, actor: int | None = None) -> Decision:
        """The greedy (or ε-greedy) skill, or the forced skill ``actor``."""
        self._check_actor(actor)
        image, sensors = self._obs(obs)
        q = None
        if actor is None:
            q = self.network(image, sensors)[0].cpu().numpy()
            actor = epsilon_greedy(q, self.epsilon if explore else 0.0, self.rng)
        return Decision(action=FIXED_ACTIONS[actor].copy(), actor=actor, values=q)
