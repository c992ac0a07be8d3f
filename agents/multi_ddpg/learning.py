"""multi-DDPG learner (thesis §4.2, Algorithm 4.1), line by line.

One update on a minibatch (every executed action is scored by all G reward functions,
so ``rewards`` is (B, G)):

1. target   g* = update_count mod G — one target actor chosen iteratively per training
            iteration, used for every transition and every g                 (§4.2)
            y_g = r_g + γ·(1 − terminated)·Q'_g(s', π'_{g*}(s'))              (eq 4.2)
2. critic   minimise mean over the batch of Σ_g (Q_g(s, a) − y_g)² + L2        (eq 4.1)
3. actors   each actor g ascends ∇_a Q_g(s, a)|_{a=π_g(s)} · ∇_θg π_g(s)       (eq 4.3)
            — only output neuron g of the critic drives actor g
4. targets  θ' ← (1 − φ)·θ' + φ·θ                                              (eq 4.4)

All G actors are updated together as one grouped computation; each actor's loss
touches only its own slice of the stacked actor weights, so the G updates are exactly
the G separate updates of Algorithm 4.1's inner loop. The actors step after the critic
and use the updated critic on the conv features computed for the critic's update.
"""

from __future__ import annotations

import torch

from agents.common import health
from agents.common.batch import Batch, TensorBatch
from agents.common.learning import Exploration, LearnerBase, metrics, named
from agents.common.optim import Owner
from agents.common.spec import ObsSpec
from agents.common.targets import bootstrapped_target
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.networks import MultiDDPGNetworks
from hddpg.metrics import Figures


def parameter_owners(net: MultiDDPGNetworks, config: MultiDDPGConfig) -> dict[str, Owner]:
    """Which optimiser updates which layers — the one place this is decided.

    The conv part is shared by the critic and all actors and updated by the critic only
    ("only the leading network updates the shared part", §3.6.1, kept in §4.1); the
    actors update only their own fully connected layers. ``conv_lr`` sets the conv
    stack's own learning rate within the critic's optimiser.
    """
    critic = named(net.critic, "critic") + named(net.acting.trunk, "acting.trunk")
    convs = net.acting.trunk.convs
    conv_lr = (
        {n: config.conv_lr for n, _ in named(convs, "acting.trunk.convs")}
        if config.conv_lr is not None and convs is not None
        else None
    )
    actors = named(net.acting.actors, "acting.actors")
    return {
        "critic": Owner(
            "critic",
            critic,
            config.critic_lr,
            l2=config.critic_l2,
            l2_style=config.l2_style,
            lrs=conv_lr,
        ),
        "actors": Owner(
            "actors",
            actors,
            config.actor_lr,
            grouped=[n for n, _ in actors],
            l2=config.actor_l2,
            l2_style=config.l2_style,
        ),
    }


class MultiDDPGLearner(LearnerBase[MultiDDPGConfig, MultiDDPGNetworks]):
    algorithm = "multi_ddpg"

    def __init__(
        self, config: MultiDDPGConfig, spec: ObsSpec, device: str | torch.device | None = None
    ) -> None:
        super().__init__(
            config, spec, device, lambda: MultiDDPGNetworks(config, spec), config.n_actors
        )
        self.owners = parameter_owners(self.networks, config)

    # -- the equations ----------------------------------------------------------------
    def target_actor(self) -> int:
        """g*: the target actor of this training iteration, chosen in turn (§4.2, §5.3.2)."""
        return self.update_count % self.n_actors

    @torch.no_grad()
    def td_targets(self, tb: TensorBatch) -> torch.Tensor:
        """y_g = r_g + γ·(1 − terminated)·Q'_g(s', π'_{g*}(s')) for all g (eq 4.2): (B, G)."""
        t = self.targets
        features = t.acting.trunk(tb.next_image, tb.next_sensors)
        if self.config.target_actor == "own":  # ablation: head g bootstraps with actor g
            q_next = t.critic.per_head(features, t.acting.all_actions(features)).T
        else:
            q_next = t.critic(features, t.acting.action(self.target_actor(), features))
        return bootstrapped_target(tb.rewards, tb.terminated, self.config.gamma, q_next)

    def critic_loss(
        self, tb: TensorBatch, y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """mean_batch Σ_g (Q_g(s, a) − y_g)² (eq 4.1; the L2 term is the ``Owner``'s).
        Returns (loss, Q (B, G), features)."""
        net = self.networks
        features = net.acting.trunk(tb.image, tb.sensors)
        q = net.critic(features, tb.action / self.config.action_max)
        return (q - y).pow(2).sum(dim=1).mean(), q, features

    def actor_losses(self, features: torch.Tensor) -> torch.Tensor:
        """Per-actor losses −mean_batch Q_g(s, π_g(s)) (eq 4.3): (G,).

        The critic sees the state as a constant (eq 4.3 differentiates Q_g with respect to
        the action only); head g is evaluated at actor g's own action.
        """
        net = self.networks
        actions = net.acting.all_actions(features)  # (G, B, A)
        q = net.critic.per_head(features.detach(), actions)  # (G, B): Q_g(s, π_g(s))
        return -q.mean(dim=1)

    # -- one update ---------------------------------------------------------------------
    def update(self, batch: Batch) -> Figures:
        tb = self._tensors(batch, self.n_actors, self.config.action_dim)
        y = self.td_targets(tb)
        critic_loss, q, features = self.critic_loss(tb, y)
        self.owners["critic"].step(critic_loss)
        per_actor = self.actor_losses(features)
        actor_loss = per_actor.sum()
        self.owners["actors"].step(actor_loss, scale=self.actor_lr_scale)
        self._soft_update(self.config.tau)
        self.update_count += 1
        q_heads = q.detach().mean(dim=0)
        return metrics(
            loss={"critic_loss": critic_loss, "actor_loss": actor_loss},
            q={
                "q_mean": q_heads.mean(),
                **{f"q_mean_{g}": q_heads[g] for g in range(self.n_actors)},
            },
        )

    # -- health -------------------------------------------------------------------------
    @torch.no_grad()
    def health(self, probe: Batch) -> dict[str, float]:
        """What the networks do on ``probe`` (fixed replay states): the shared conv's and
        the critic's alive/active fractions, each head's Q spread across states at the
        recorded actions, how often each actor's output sits at the action bound, and the
        owners' norms of the latest measured update (``agents/common/health.py``)."""
        tb = self._tensors(probe, self.n_actors, self.config.action_dim)
        net = self.networks
        with health.ReluProbe(health.conv_relus(net.acting.trunk.convs)) as relus:
            features = net.acting.trunk(tb.image, tb.sensors)
            action = tb.action / self.config.action_max
            q = health.critic_q(relus, "critic", net.critic, features, action)
        actions = net.acting.all_actions(features)
        saturated = health.actors_saturation(actions)
        critic_q = {"critic_q": health.q_health(q, alternatives=False)}
        return health.flat_health(relus.layers, critic_q, self._measured_norms(), saturated)

    def exploration(self, env_steps: int) -> Exploration:
        """§4 keeps one constant OU σ for every actor (Table 4-1)."""
        return Exploration(sigma=(self.config.ou_sigma,) * self.n_actors, epsilon=None)
