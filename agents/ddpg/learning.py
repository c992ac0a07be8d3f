"""DDPG learner (§2.3.2, eq 2.17-2.20; Lillicrap et al. 2016), line by line.

One update on a minibatch:

1. target  y = r + γ·(1 − terminated)·Q'(s', μ'(s'))                       (eq 2.18)
2. critic  minimise mean (Q(s, a) − y)² + L2                               (eq 2.17, 2.19)
3. actor   ascend ∇_a Q(s, a)|_{a=μ(s)} · ∇_θ μ(s)                          (eq 2.20)
4. targets θ' ← (1 − τ)·θ' + τ·θ                                            (eq 4.4)

The actor's step uses the critic as just updated. The conv features of s are computed
once per update (before the critic's step) and, in the ``critic_only`` variant, reused
for the actor's step: recomputing them would cost another conv pass for a change of one
Adam step in the conv weights. Step 1 reads only the target networks, so it may run beside
the online critics' forward pass (``critic_step``; ``[learner] overlap_branches``), bit
for bit the same (``tests/agents/test_branches.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from agents.common import health
from agents.common.batch import Batch, TensorBatch
from agents.common.learning import Exploration, LearnerBase, metrics, named
from agents.common.optim import Owner
from agents.common.spec import ObsSpec
from agents.common.targets import bootstrapped_target
from agents.ddpg.config import DDPGConfig
from agents.ddpg.networks import DDPGNetworks
from hddpg.errors import ConfigError
from hddpg.metrics import Figures


def parameter_owners(net: DDPGNetworks, config: DDPGConfig) -> dict[str, Owner]:
    """Which optimiser updates which layers — the one place this is decided (§3.6.1).

    ``none``: each network updates its own conv part. ``co_trained``: both optimisers
    own the one shared conv part (each with its own Adam state, as two TensorFlow
    optimisers over overlapping variable lists would). ``critic_only``: the critic owns
    it and the actor updates only its fully connected layers.
    """
    critic = [p for name, module in net.critics().items() for p in named(module, name)]
    actor = named(net.acting.actor, "acting.actor")
    style = config.l2_style
    if config.sharing == "none":
        assert net.critic_trunk is not None  # built exactly when sharing == "none"
        critic += named(net.critic_trunk, "critic_trunk")
        actor += named(net.acting.trunk, "acting.trunk")
    else:
        critic += named(net.acting.trunk, "acting.trunk")
        if config.sharing == "co_trained":
            actor += named(net.acting.trunk, "acting.trunk")
    return {
        "critic": Owner("critic", critic, config.critic_lr, l2=config.critic_l2, l2_style=style),
        "actor": Owner("actor", actor, config.actor_lr, l2=config.actor_l2, l2_style=style),
    }


def dpg_actor_loss(critic_q: torch.Tensor) -> torch.Tensor:
    """−mean Q(s, μ(s)); its gradient w.r.t. the actor is eq 2.20's ∇_a Q · ∇_θ μ when the
    critic's view of the state is held constant (see ``DDPGLearner.actor_loss``)."""
    return -critic_q.mean()


class DDPGLearner(LearnerBase[DDPGConfig, DDPGNetworks]):
    algorithm = "ddpg"

    def __init__(
        self,
        config: DDPGConfig,
        spec: ObsSpec,
        device: str | torch.device | None = None,
        build: Callable[[], DDPGNetworks] | None = None,
    ) -> None:
        """``build``: the networks (DDPG's, or a subclass's with more critics: TD3)."""
        build = build or (lambda: DDPGNetworks(config, spec))
        super().__init__(config, spec, device, build, n_actors=1)
        self.owners = parameter_owners(self.networks, config)

    # -- the equations ----------------------------------------------------------------
    def reward(self, tb: TensorBatch) -> torch.Tensor:
        """The basic task's reward column, or the compound (meta) reward."""
        if self.config.reward == "meta":
            return tb.meta_reward
        return tb.rewards[:, self.config.task_index]

    @torch.no_grad()
    def target_next(self, tb: TensorBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """The target critic's features of s' and the target actor's μ'(s') (tanh units)."""
        t = self.targets
        f_critic = t.critic_features(tb.next_image, tb.next_sensors)
        f_actor = f_critic if t.shared else t.acting.trunk(tb.next_image, tb.next_sensors)
        return f_critic, t.acting.action(f_actor)

    @torch.no_grad()
    def td_target(self, tb: TensorBatch) -> torch.Tensor:
        """y = r + γ·(1 − terminated)·Q'(s', μ'(s')) (eq 2.18), from the target networks."""
        f_critic, a_next = self.target_next(tb)
        q_next = self.targets.critic(f_critic, a_next).squeeze(1)
        return bootstrapped_target(self.reward(tb), tb.terminated, self.config.gamma, q_next)

    def critic_values(self, tb: TensorBatch) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Q_i(s, a) of every critic the critic's optimiser owns (DDPG: one; TD3: its
        twins), and the critic features of s they share. Needs no target: it may run
        beside ``td_target``."""
        net = self.networks
        features = net.critic_features(tb.image, tb.sensors)
        action = tb.action / self.config.action_max
        return [c(features, action).squeeze(1) for c in net.critics().values()], features

    @staticmethod
    def squared_errors(qs: list[torch.Tensor], y: torch.Tensor) -> torch.Tensor:
        """Σ_i mean (Q_i(s, a) − y)²: every critic towards the one target (eq 2.17)."""
        loss = (qs[0] - y).pow(2).mean()
        for q in qs[1:]:
            loss = loss + (q - y).pow(2).mean()
        return loss

    def critic_loss(
        self, tb: TensorBatch, y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """mean (Q(s, a) − y)² (eq 2.17; the critic's ``Owner`` adds the L2 term's gradient),
        summed over the critics. Returns (loss, Q(s, a) of the first, critic features of s)."""
        qs, features = self.critic_values(tb)
        return self.squared_errors(qs, y), qs[0], features

    def critic_step(self, tb: TensorBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Steps 1–2: the target beside the online critics' forward pass (they share no
        parameter: ``agents/common/branches.py``), then the critics' step. Returns what
        ``critic_loss`` does."""
        with self.branches.beside(lambda: self.td_target(tb)) as target:
            qs, features = self.critic_values(tb)
        loss = self.squared_errors(qs, target.result())
        self.owners["critic"].step(loss)
        return loss, qs[0], features

    def actor_loss(self, tb: TensorBatch, critic_features: torch.Tensor) -> torch.Tensor:
        """Eq 2.20: the gradient reaches the actor through a = μ(s) only.

        The critic's view of the state is a constant here (``critic_features.detach()``):
        eq 2.20 differentiates Q with respect to the action, not the state, so in the
        shared variants the actor's gradient reaches the conv part only through the
        actor's own input.
        """
        net = self.networks
        if self.config.sharing == "critic_only":
            actor_features = critic_features
        else:
            actor_features = net.acting.trunk(tb.image, tb.sensors)
        q = net.critic(critic_features.detach(), net.acting.action(actor_features)).squeeze(1)
        return dpg_actor_loss(q)

    # -- one update ---------------------------------------------------------------------
    def batch_tensors(self, batch: Batch) -> TensorBatch:
        """``batch`` on the device, checked to hold the reward column ``task_index``."""
        tb = self._tensors(batch, None, self.config.action_dim)
        if tb.rewards.shape[1] <= self.config.task_index:
            raise ConfigError(
                f"agent.task_index: {self.config.task_index} outside the batch's "
                f"{tb.rewards.shape[1]} rewards"
            )
        return tb

    def update(self, batch: Batch) -> Figures:
        tb = self.batch_tensors(batch)
        critic_loss, q, features = self.critic_step(tb)
        actor_loss = self.actor_loss(tb, features)
        self.owners["actor"].step(actor_loss)
        self._soft_update(self.config.tau)
        self.update_count += 1
        return metrics(
            loss={"critic_loss": critic_loss, "actor_loss": actor_loss}, q={"q_mean": q.mean()}
        )

    # -- health -------------------------------------------------------------------------
    @torch.no_grad()
    def health(self, probe: Batch) -> dict[str, float]:
        """What the networks do on ``probe`` (fixed replay states): every conv and FC
        layer's alive/active fractions (``actor_``/``critic_`` convs when each network has
        its own), the critic's Q spread across states at the recorded actions, how often
        the actor's output sits at the action bound, and the owners' norms of the latest
        measured update (``agents/common/health.py``)."""
        tb = self._tensors(probe, None, self.config.action_dim)
        net = self.networks
        modules = health.conv_relus(net.acting.trunk.convs, "" if net.shared else "actor_")
        if net.critic_trunk is not None:
            modules.update(health.conv_relus(net.critic_trunk.convs, "critic_"))
        for i, layer in enumerate(net.acting.actor.layers[:-1]):
            modules[f"actor_fc{i + 1}"] = layer
        with health.ReluProbe(modules) as relus:
            f_critic = net.critic_features(tb.image, tb.sensors)
            f_actor = f_critic if net.shared else net.acting.trunk(tb.image, tb.sensors)
            action = tb.action / self.config.action_max
            q = health.critic_q(relus, "critic", net.critic, f_critic, action)
            saturated = {"actor.saturated": health.saturation(net.acting.action(f_actor))}
        critic_q = {"critic_q": health.q_health(q, alternatives=False)}
        return health.flat_health(relus.layers, critic_q, self._measured_norms(), saturated)

    def exploration(self, env_steps: int) -> Exploration:
        """DDPG explores with a constant OU σ (Lillicrap et al.)."""
        return Exploration(sigma=(self.config.ou_sigma,), epsilon=None)
