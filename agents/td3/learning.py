"""TD3 learner (Fujimoto et al. 2018, Algorithm 1), line by line.

One update on a minibatch:

1. target  ã = clip(μ'(s') + clip(ε, −c, c), −1, 1),  ε ~ N(0, σ̃²)       (§5.3, eq 14)
           y = r + γ·(1 − terminated)·min(Q1'(s', ã), Q2'(s', ã))         (§4.2, eq 10)
2. critics minimise mean (Q1(s, a) − y)² + mean (Q2(s, a) − y)²  (one optimiser)
3. every d-th update (the 2nd, 4th, … for d = 2; §5.1):
   actor   ascend ∇_a Q1(s, a)|_{a=μ(s)} · ∇_θ μ(s)                         (DDPG's eq 2.20)
   targets θ' ← (1 − τ)·θ' + τ·θ for the actor and both critics             (eq 4.4)

What is DDPG's is DDPG's (``agents.ddpg.learning``): the reward column, the critics'
ownership of the conv part per sharing variant, the features of s computed once and
reused for the actor's step, the actor's loss through Q1 with the critic's view of the
state held constant, the constant exploration σ.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from agents.common import health
from agents.common.batch import Batch, TensorBatch
from agents.common.learning import metrics
from agents.common.spec import ObsSpec
from agents.common.targets import bootstrapped_target
from agents.common.weights import WeightsError
from agents.core import LearnerState
from agents.ddpg.learning import DDPGLearner
from agents.td3.config import TD3Config
from agents.td3.networks import TD3Networks
from hddpg.metrics import Figures


def smoothed_target_action(
    mu_next: torch.Tensor, noise: torch.Tensor, noise_clip: float
) -> torch.Tensor:
    """Target policy smoothing (§5.3, eq 14): ã = clip(μ'(s') + clip(ε, −c, c), −1, 1), in
    the tanh's units; ``noise`` is ε, already scaled by σ̃."""
    return (mu_next + noise.clamp(-noise_clip, noise_clip)).clamp(-1.0, 1.0)


class TD3Learner(DDPGLearner):
    algorithm = "td3"
    config: TD3Config
    networks: TD3Networks
    targets: TD3Networks

    def __init__(
        self, config: TD3Config, spec: ObsSpec, device: str | torch.device | None = None
    ) -> None:
        super().__init__(config, spec, device, build=lambda: TD3Networks(config, spec))
        self.last_actor_loss: float | None = None
        """The latest delayed actor step's loss, reported with every update after it."""

    # -- the equations ----------------------------------------------------------------
    def smoothing_noise(self, shape: torch.Size) -> torch.Tensor:
        """ε ~ N(0, σ̃²) from the learner's own generator (checkpointed with it)."""
        eps = torch.randn(shape, generator=self.rng).to(self.device)
        return eps * self.config.target_noise

    @torch.no_grad()
    def td_target(self, tb: TensorBatch, noise: torch.Tensor | None = None) -> torch.Tensor:
        """y = r + γ·(1 − terminated)·min_i Q_i'(s', ã): the clipped double-Q target
        (eq 10) at the smoothed target action (eq 14). ``noise``: ε (scaled by σ̃) to
        use instead of a fresh draw."""
        f_critic, mu_next = self.target_next(tb)
        if noise is None:
            noise = self.smoothing_noise(mu_next.shape)
        a = smoothed_target_action(mu_next, noise, self.config.target_noise_clip)
        t = self.targets
        q_next = torch.minimum(t.critic(f_critic, a), t.critic2(f_critic, a)).squeeze(1)
        return bootstrapped_target(self.reward(tb), tb.terminated, self.config.gamma, q_next)

    # -- one update ---------------------------------------------------------------------
    def update(self, batch: Batch) -> Figures:
        tb = self.batch_tensors(batch)
        critic_loss, q, features = self.critic_step(tb)  # both critics towards the one y
        self.update_count += 1
        if self.update_count % self.config.policy_delay == 0:  # delayed policy updates
            actor_loss = self.actor_loss(tb, features)  # through Q1, as DDPG's
            self.owners["actor"].step(actor_loss)
            self._soft_update(self.config.tau)
            self.last_actor_loss = float(actor_loss.detach())
        delayed = {} if self.last_actor_loss is None else {"actor_loss": self.last_actor_loss}
        return metrics(loss={"critic_loss": critic_loss, **delayed}, q={"q_mean": q.mean()})

    # -- health -------------------------------------------------------------------------
    @torch.no_grad()
    def health(self, probe: Batch) -> dict[str, float]:
        """DDPG's measurements (trunk, actor, Q1 as ``critic_*``) and the twin critic's:
        its hidden layers ``critic2_fc*`` and Q spread ``critic2_q``."""
        values = super().health(probe)
        tb = self._tensors(probe, None, self.config.action_dim)
        net = self.networks
        with health.ReluProbe({}) as relus:
            features = net.critic_features(tb.image, tb.sensors)
            action = tb.action / self.config.action_max
            q2 = health.critic_q(relus, "critic2", net.critic2, features, action)
        twin = {"critic2_q": health.q_health(q2, alternatives=False)}
        values.update(health.flat_health(relus.layers, twin, {}))
        return values

    # -- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> LearnerState:
        """DDPG's, and the latest actor loss (so a restored learner reports the same)."""
        return {**super().state_dict(), "last_actor_loss": self.last_actor_loss}

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        last = state.get("last_actor_loss") if isinstance(state, Mapping) else None
        if last is not None and not isinstance(last, float):
            raise WeightsError(f"checkpoint.last_actor_loss: expected a float, got {last!r}")
        super().load_state_dict(state)
        self.last_actor_loss = last
