"""h-DDPG learner (thesis §5.2-§5.3, Algorithm 5.1), line by line.

One update on a (balanced, §5.3.2) minibatch, in the order of hierarchy priority the
text of §5.2 gives — basic level first, then the meta critic (Algorithm 5.1's box
lists the meta update first; we follow the text and the issue):

1. targets  g* = update_count mod G, one target actor chosen in turn       (§5.3.2)
            y_b,g = r_b,g + γ_b·(1 − terminated)·Q'_b,g(s', π'_{g*}(s'))   (eq 4.2)
            y_m   = r_m + γ_m·(1 − terminated)·max_g Q'_m(s', g)             (eq 5.2)
            (``meta_double``: Q'_m(s', argmax_g Q_m(s', g)), Double DQN;
             ``meta_advantage_alpha``: − α·(max_g Q'_m(s, g) − Q'_m(s, g_t));
             ``meta_n_step``: n' ≤ n rewards, then γ_m^n' bootstraps from s_t+n')
2. basic critic  minimise mean Σ_g (Q_b,g(s, a) − y_b,g)² + L2              (eq 4.1)
3. actors   each actor g ascends ∇_a Q_b,g(s, a)|_{a=π_g(s)} · ∇ π_g(s)    (eq 4.3)
4. meta critic   minimise mean (Q_m(s, g_t) − y_m)² + L2, g_t = the actor that
            acted                                                           (eq 5.1)
5. all targets   θ' ← (1 − φ)·θ' + φ·θ                                      (eq 4.4)

Who updates what (§5.2), decided in ``parameter_owners``: the shared (traditional)
conv layers by the meta critic only; the basic critic's mlpconv by the basic critic
and by the actors (the actors' gradient reaches it through their input features, the
only path eq 4.3 has). The shared maps are computed once per update — the basic level
does not change them — and the mlpconv features are recomputed for the actors after
the basic critic's step, so every gradient is taken at the current weights.

Steps 4 and 2–3 own disjoint parameters, and step 1 reads only the target networks,
so ``update`` may run them side by side (``agents/common/branches.py``): step 1 beside
the online shared maps, step 4 beside steps 2–3. The result is the same bit for bit.

One target copy of the whole model is soft-updated: the target shared conv serves the
target meta critic, target basic critic and target actors alike.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from agents.common import health
from agents.common.batch import Batch, BatchError, TensorBatch
from agents.common.learning import Exploration, LearnerBase, metrics, named
from agents.common.optim import Owner
from agents.common.spec import ObsSpec
from agents.common.targets import bootstrapped_target, soft_update
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.exploration import epsilon, ou_sigma
from agents.hddpg.networks import HDDPGNetworks
from hddpg.metrics import Figures


def parameter_owners(net: HDDPGNetworks, config: HDDPGConfig) -> dict[str, Owner]:
    """Which optimiser updates which layers — the one place this is decided (§5.2).

    "All traditional convolutional layers will be updated by the meta critic and fixed
    when updating other networks. The mlpconv layer will be updated by the basic critic
    and actor networks." The mlpconv therefore sits in two optimisers (each with its own
    Adam state, as two TensorFlow optimisers over overlapping variable lists would).
    """
    a = net.acting
    mlpconv = named(a.basic_mlpconv, "acting.basic_mlpconv") if a.basic_mlpconv else []
    shared = named(a.shared_conv, "acting.shared_conv") if a.shared_conv else []
    actors = named(a.actors, "acting.actors")
    style = config.l2_style
    shared_lr = {n: config.shared_conv_lr for n, _ in shared} if config.shared_conv_lr else None
    return {
        "basic_critic": Owner(
            "basic_critic",
            named(net.basic_critic, "basic_critic") + mlpconv,
            config.basic_lr,
            l2=config.basic_l2,
            l2_style=style,
        ),
        "actors": Owner(
            "actors",
            actors + mlpconv,
            config.actor_lr,
            grouped=[n for n, _ in actors],
            l2=config.actor_l2,
            l2_style=style,
        ),
        "meta_critic": Owner(
            "meta_critic",
            named(a.meta_critic, "acting.meta_critic") + shared,
            config.meta_lr,
            l2=config.meta_l2,
            l2_style=style,
            lrs=shared_lr,
            clip_norm=config.meta_grad_clip,
        ),
    }


class HDDPGLearner(LearnerBase[HDDPGConfig, HDDPGNetworks]):
    algorithm = "hddpg"

    def __init__(
        self, config: HDDPGConfig, spec: ObsSpec, device: str | torch.device | None = None
    ) -> None:
        super().__init__(config, spec, device, lambda: HDDPGNetworks(config, spec), config.n_actors)
        self.owners = parameter_owners(self.networks, config)
        pairs = list(zip(self.targets.named_parameters(), self.networks.parameters(), strict=True))

        def group(meta: bool) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
            chosen = [(t, o) for (n, t), o in pairs if n.startswith("acting.meta_critic.") == meta]
            return [t for t, _ in chosen], [o for _, o in chosen]

        self._meta_pairs, self._other_pairs = group(True), group(False)

    def _soft_update(self, phi: float) -> None:
        """Eq 4.4 for every target; with ``meta_tau`` the target meta critic's FC layers
        follow at that φ instead, everything else at ``phi``."""
        meta_tau = self.config.meta_tau
        if meta_tau is None:
            super()._soft_update(phi)
            return
        soft_update(*self._other_pairs, phi)
        soft_update(*self._meta_pairs, meta_tau)

    # -- the equations ----------------------------------------------------------------
    def target_actor(self) -> int:
        """g*: the target actor of this training iteration, chosen in turn (§5.3.2)."""
        return self.update_count % self.n_actors

    @torch.no_grad()
    def td_targets(self, tb: TensorBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(y_m (B,) of eq 5.2, y_b (B, G) of eq 4.2), from the target networks."""
        t = self.targets
        maps = t.acting.shared_maps(tb.next_image)
        gamma = self.config.meta_gamma
        if self.config.meta_n_step == 1:
            next_value = self._meta_value(maps, tb.next_image, tb.next_sensors)
            y_meta = bootstrapped_target(tb.meta_reward, tb.terminated, gamma, next_value)
        else:
            y_meta = self._n_step_target(tb)
        alpha = self.config.meta_advantage_alpha
        if alpha:  # advantage learning: the acted choice's target lowered by its gap in s
            q_now = t.acting.meta_q(t.acting.shared_maps(tb.image), tb.sensors)
            acted = q_now.gather(1, tb.actor.unsqueeze(1)).squeeze(1)
            y_meta = y_meta - alpha * (q_now.max(dim=1).values - acted)
        features = t.acting.basic_features(maps, tb.next_sensors)
        q_basic = t.basic_critic(features, t.acting.action(self.target_actor(), features))
        y_basic = bootstrapped_target(tb.rewards, tb.terminated, self.config.basic_gamma, q_basic)
        return y_meta, y_basic

    def _meta_value(
        self, maps: list[torch.Tensor], image: torch.Tensor | None, sensors: torch.Tensor
    ) -> torch.Tensor:
        """The bootstrap value of a next state (B,): max_g Q'_m, or with ``meta_double``
        the target's value of the online meta critic's choice. ``maps``: the target's."""
        q_meta = self.targets.acting.meta_q(maps, sensors)
        if not self.config.meta_double:
            return q_meta.max(dim=1).values
        online = self.networks.acting  # g* by the online meta critic, valued by the target
        g_star = online.meta_q(online.shared_maps(image), sensors).argmax(1)
        return q_meta.gather(1, g_star.unsqueeze(1)).squeeze(1)

    def _n_step_target(self, tb: TensorBatch) -> torch.Tensor:
        """y_m over the n' steps replay chained (``Batch.n_step``): the discounted rewards,
        then γ_m^n'·(1 − terminated)·V'(s_t+n')."""
        ns = tb.n_step
        if ns is None:
            raise BatchError("batch.n_step: meta_n_step > 1 needs replay built with n_step")
        n = ns.meta_rewards.shape[1]
        if n > self.config.meta_n_step:
            raise BatchError(f"batch.n_step: {n} steps, more than meta_n_step")
        gamma = self.config.meta_gamma
        powers = gamma ** torch.arange(n, device=ns.meta_rewards.device, dtype=torch.float32)
        returns = (ns.meta_rewards * powers).sum(dim=1)
        maps = self.targets.acting.shared_maps(ns.next_image)
        value = self._meta_value(maps, ns.next_image, ns.next_sensors)
        discount = torch.pow(torch.tensor(gamma, device=value.device), ns.steps.float())
        return bootstrapped_target(returns, ns.terminated, discount, value)

    def basic_critic_loss(
        self, tb: TensorBatch, maps: list[torch.Tensor], y_basic: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """mean_batch Σ_g (Q_b,g(s, a) − y_b,g)² (eq 4.1; L2 is the ``Owner``'s). (loss, Q_b)."""
        net = self.networks
        features = net.acting.basic_features(maps, tb.sensors)
        q = net.basic_critic(features, tb.action / self.config.action_max)
        return (q - y_basic).pow(2).sum(dim=1).mean(), q

    def actor_losses(self, tb: TensorBatch, maps: list[torch.Tensor]) -> torch.Tensor:
        """Per-actor losses −mean_batch Q_b,g(s, π_g(s)) (eq 4.3): (G,).

        The basic critic sees the state as a constant (eq 4.3 differentiates with
        respect to the action only); the actors' own input features are live, which is
        how their gradient reaches the mlpconv (§5.2).
        """
        net = self.networks
        features = net.acting.basic_features(maps, tb.sensors)
        q = net.basic_critic.per_head(features.detach(), net.acting.all_actions(features))
        return -q.mean(dim=1)

    def meta_critic_loss(
        self, tb: TensorBatch, maps: list[torch.Tensor], y_meta: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """mean (Q_m(s, g_t) − y_m)² (eq 5.1; L2 is the ``Owner``'s), g_t the acting actor.

        With ``meta_loss = "huber"`` the square becomes DQN's Huber loss (δ = 1, twice
        ``smooth_l1`` so it equals the square for |error| ≤ 1)."""
        q_all = self.networks.acting.meta_q(maps, tb.sensors)
        q = q_all.gather(1, tb.actor.unsqueeze(1)).squeeze(1)
        if self.config.meta_loss == "huber":
            return 2.0 * F.smooth_l1_loss(q, y_meta), q
        return (q - y_meta).pow(2).mean(), q

    # -- one update ---------------------------------------------------------------------
    def update(self, batch: Batch) -> Figures:
        tb = self._tensors(batch, self.n_actors, self.config.action_dim)
        if bool((tb.actor < 0).any()) or bool((tb.actor >= self.n_actors).any()):
            raise BatchError(f"batch.actor: expected actor ids in 0..{self.n_actors - 1}")
        with self.branches.beside(lambda: self.td_targets(tb)) as targets:
            maps = self.networks.acting.shared_maps(tb.image)
        y_meta, y_basic = targets.result()
        with self.branches.beside(lambda: self._meta_step(tb, maps, y_meta)) as meta:
            basic_loss, q_basic = self.basic_critic_loss(tb, maps, y_basic)
            self.owners["basic_critic"].step(basic_loss)
            per_actor = self.actor_losses(tb, maps)
            actor_loss = per_actor.sum()
            self.owners["actors"].step(actor_loss, scale=self.actor_lr_scale)
        meta_loss, q_meta = meta.result()
        self._soft_update(self.config.tau)
        self.update_count += 1
        q_heads = q_basic.detach().mean(dim=0)
        return metrics(
            loss={
                "basic_critic_loss": basic_loss,
                "actor_loss": actor_loss,
                "meta_critic_loss": meta_loss,
            },
            q={
                "meta_q_mean": q_meta.mean(),
                "q_mean": q_heads.mean(),
                **{f"q_mean_{g}": q_heads[g] for g in range(self.n_actors)},
            },
        )

    def _meta_step(
        self, tb: TensorBatch, maps: list[torch.Tensor], y_meta: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Step 4: the meta critic and the shared convs it owns — no parameter the basic
        level reads, so it may run beside steps 2–3 (``LearnerBase.branches``)."""
        meta_loss, q_meta = self.meta_critic_loss(tb, maps, y_meta)
        self.owners["meta_critic"].step(meta_loss)
        return meta_loss, q_meta

    # -- health -------------------------------------------------------------------------
    @torch.no_grad()
    def health(self, probe: Batch) -> dict[str, float]:
        """What the networks do on ``probe`` (fixed replay states): every ReLU layer's
        alive/active fractions, the meta critic's Q spread and greedy choices, the basic
        critic's Q spread at the recorded actions, how often each actor's output sits at
        the action bound, and the owners' norms of the latest measured update
        (``agents/common/health.py``)."""
        tb = self._tensors(probe, self.n_actors, self.config.action_dim)
        a, critic = self.networks.acting, self.networks.basic_critic
        relus: dict[str, torch.nn.Module] = {}
        if a.shared_conv is not None and a.basic_mlpconv is not None:
            relus.update({f"conv{i + 1}": m for i, m in enumerate(a.shared_conv.layers)})
            relus["mlpconv"] = a.basic_mlpconv.conv
            for i, p in enumerate(a.basic_mlpconv.perceptrons):
                relus[f"mlpconv_p{i + 1}"] = p
        for i, layer in enumerate(a.meta_critic.layers[:-1]):
            relus[f"meta_fc{i + 1}"] = layer
        with health.ReluProbe(relus) as probe_relus:
            maps = a.shared_maps(tb.image)
            q_meta = a.meta_q(maps, tb.sensors)
            features = a.basic_features(maps, tb.sensors)
            action = tb.action / self.config.action_max
            q_basic = health.critic_q(probe_relus, "basic", critic, features, action)
        # the basic critic's G heads are per-task values, not alternatives (eq 4.1)
        basic_q = health.q_health(q_basic, alternatives=False)
        q = {"meta_q": self._choice_health("meta_q", q_meta), "basic_q": basic_q}
        actions = a.all_actions(features)
        saturated = health.actors_saturation(actions)
        return health.flat_health(probe_relus.layers, q, self._measured_norms(), saturated)

    def exploration(self, env_steps: int) -> Exploration:
        """σ_g from eq 5.3 on the latest test scores, ε from the linear schedule."""
        c = self.config
        sigma = ou_sigma(self.test_performance, c.ou_sigma_init, c.ou_sigma_min)
        eps = epsilon(env_steps, c.epsilon_start, c.epsilon_end, c.epsilon_anneal_steps)
        return Exploration(sigma=tuple(float(s) for s in sigma), epsilon=eps)
