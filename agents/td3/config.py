"""TD3 settings: DDPG's (network, sharing, reward, sensors: ``agents.ddpg.config``) with
the defaults of Fujimoto et al. 2018 (their appendix C, Table 3) and the three settings
the paper adds.

Where the paper departs from DDPG's defaults: Adam at 1e-3 for actor and critic (DDPG's
actor 1e-4), τ 0.005 (0.001), minibatch 100 (64), no L2 on the critic (1e-2), the action
entering the critic's first layer (Lillicrap's second), and exploration by uncorrelated
Gaussian noise N(0, 0.1) of the action range — an OU process with θ = dt = 1 is exactly
that (x ← x + θ(μ − x)dt + σ√dt·ε = σε), so the policy is DDPG's. The paper starts with
1 000 steps of uniformly random actions; here, as for every algorithm, the policy acts
from the start and ``learning_starts`` (1 000) transitions come before the first update.
"""

from __future__ import annotations

from dataclasses import dataclass

from agents.common import checks
from agents.common.config import NoiseUnits
from agents.ddpg.config import DDPGConfig


@dataclass(frozen=True)
class TD3Config(DDPGConfig):
    """One TD3 agent: one actor, twin critics.

    ``policy_delay`` d: the actor and every target network are updated once per d critic
    updates (§5.1). ``target_noise`` σ̃ and ``target_noise_clip`` c: target policy
    smoothing, ã = clip(μ'(s') + clip(ε, −c, c), −1, 1), ε ~ N(0, σ̃²) (§5.3, eq 14), in
    the tanh's [−1, 1] units, i.e. 0.2 and 0.5 of the action's half range as in the paper.
    """

    critic_action_layer: int = 0
    critic_lr: float = 1e-3
    actor_lr: float = 1e-3
    critic_l2: float = 0.0
    tau: float = 5e-3
    batch_size: int = 100
    ou_theta: float = 1.0
    ou_sigma: float = 0.1
    noise_units: NoiseUnits = "normalized"
    policy_delay: int = 2
    target_noise: float = 0.2
    target_noise_clip: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive(self, "policy_delay")
        checks.require(
            isinstance(self.policy_delay, int),
            "TD3Config.policy_delay",
            "an integer",
            self.policy_delay,
        )
        checks.non_negative(self, "target_noise", "target_noise_clip")
