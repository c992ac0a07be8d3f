"""DDPG (eq 2.17-2.20, eq 4.4): targets, the actor's gradient, sharing variants, L2."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch
from numpy_nets import critic, mlp, scaled_sensors

from agents.common.optim import l2_penalty
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig
from agents.ddpg.learning import DDPGLearner

IMAGE = ObsSpec(frame_stack=3, image=True)
SENSORS = ObsSpec(frame_stack=3, image=False)


def test_td_target_matches_eq_2_18_by_hand_and_only_terminals_cut_the_bootstrap(make_batch):
    rng = np.random.default_rng(0)
    config = DDPGConfig(batch_size=6, task_index=1, gamma=0.99)
    learner = DDPGLearner(config, SENSORS, device="cpu")
    learner.update(make_batch(SENSORS, 3, 6, rng))  # targets now differ from the online nets
    terminated = np.array([True, False, False, True, False, False])
    truncated = np.array([False, True, False, True, False, True])
    batch = make_batch(SENSORS, 3, 6, rng, terminated=terminated, truncated=truncated)

    y = learner.td_target(batch.to_tensors(learner.device)).numpy()

    t = learner.targets
    f = scaled_sensors(batch.next_sensors, config.sensor_scale)
    a_next = np.tanh(mlp(f, t.acting.actor))
    q_next = critic(f, a_next, t.critic)[:, 0]
    r = batch.rewards[:, 1]
    expected = r + 0.99 * (~terminated) * q_next
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-6)
    # truncated but not terminated (index 1, 5): the full γ·Q' is added
    np.testing.assert_allclose(y[[1, 5]], r[[1, 5]] + 0.99 * q_next[[1, 5]], rtol=1e-5)
    np.testing.assert_allclose(y[[0, 3]], r[[0, 3]])


def test_compound_baseline_learns_from_the_meta_reward(make_batch):
    rng = np.random.default_rng(0)
    batch = make_batch(SENSORS, 4, 5, rng, terminated=np.ones(5, bool))
    learner = DDPGLearner(DDPGConfig(reward="meta"), SENSORS, device="cpu")
    y = learner.td_target(batch.to_tensors(learner.device)).numpy()
    np.testing.assert_allclose(y, batch.meta_reward)


def test_actor_gradient_is_the_action_gradient_times_the_policy_jacobian(make_batch):
    """Eq 2.20: ∇θ = ∇_a Q(s, a)|a=μ(s) · ∇θ μ(s) — no path through the critic's state input,
    even when the conv part is shared and co-trained."""
    rng = np.random.default_rng(0)
    learner = DDPGLearner(DDPGConfig(sharing="co_trained"), IMAGE, device="cpu")
    tb = make_batch(IMAGE, 1, 4, rng).to_tensors(learner.device)
    owned = learner.owners["actor"].params
    features = learner.networks.critic_features(tb.image, tb.sensors)
    got = torch.autograd.grad(learner.actor_loss(tb, features), owned)

    net = learner.networks
    mu = net.acting(tb.image, tb.sensors)
    a = mu.detach().requires_grad_()
    q = net.critic(net.critic_features(tb.image, tb.sensors), a).squeeze(1)
    dq_da = torch.autograd.grad(q.mean(), a)[0]
    expected = torch.autograd.grad(mu, owned, grad_outputs=-dq_da)
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e, rtol=1e-4, atol=1e-7)
    trunk = {id(p) for p in net.acting.trunk.parameters()}
    assert any(id(p) in trunk and float(g.abs().sum()) > 0 for p, g in zip(owned, got, strict=True))


def gradient_counts(learner, batch) -> Counter:
    """How many gradients autograd computes for each parameter during one ``update``."""
    counts: Counter = Counter()
    handles = [
        p.register_hook(lambda g, n=name: counts.update([n]))
        for name, p in learner.networks.named_parameters()
    ]
    learner.update(batch)
    for h in handles:
        h.remove()
    return counts


@pytest.mark.parametrize(
    ("sharing", "trunk_grads", "critic_trunk_grads"),
    [("critic_only", 1, None), ("co_trained", 2, None), ("none", 1, 1)],
)
def test_sharing_variants_route_gradients_to_the_conv_part_as_section_3_6_1_says(
    sharing, trunk_grads, critic_trunk_grads, make_batch
):
    rng = np.random.default_rng(0)
    learner = DDPGLearner(DDPGConfig(sharing=sharing, batch_size=4), IMAGE, device="cpu")
    counts = gradient_counts(learner, make_batch(IMAGE, 1, 4, rng))
    owners = learner.ownership()
    for name, _ in learner.networks.named_parameters():
        if name.startswith("acting.trunk."):
            assert counts[name] == trunk_grads, name
            expected = {"critic_only": ["critic"], "co_trained": ["critic", "actor"]}
            assert owners[name] == expected.get(sharing, ["actor"])
        elif name.startswith("critic_trunk."):
            assert counts[name] == critic_trunk_grads and owners[name] == ["critic"]
        else:
            assert counts[name] == 1, name
            assert owners[name] == (["actor"] if name.startswith("acting.actor") else ["critic"])


@pytest.mark.parametrize(("sharing", "trunk_moves"), [("critic_only", False), ("co_trained", True)])
def test_with_a_frozen_critic_only_a_co_trained_conv_part_moves(sharing, trunk_moves, make_batch):
    rng = np.random.default_rng(0)
    learner = DDPGLearner(DDPGConfig(sharing=sharing, critic_lr=1e-12), IMAGE, device="cpu")
    before = {n: p.detach().clone() for n, p in learner.networks.named_parameters()}
    learner.update(make_batch(IMAGE, 1, 4, rng))
    for n, p in learner.networks.named_parameters():
        moved = not torch.allclose(p, before[n], rtol=0, atol=1e-9)
        if n.startswith("acting.trunk."):
            assert moved == trunk_moves, n
        elif n.startswith("acting.actor."):
            assert moved, n


def test_l2_penalty_adds_the_gradient_of_half_coef_squared_weights_of_owned_layers(make_batch):
    """The critic's step follows ∇(loss + 0.01·½Σ‖W‖²) over the weights it owns — the
    shared conv part included, biases excluded — exactly ``l2_penalty``'s gradient."""
    rng = np.random.default_rng(0)
    learner = DDPGLearner(DDPGConfig(critic_l2=0.01), IMAGE, device="cpu")
    owner = learner.owners["critic"]
    tb = make_batch(IMAGE, 1, 4, rng).to_tensors(torch.device("cpu"))
    y = learner.td_target(tb)
    loss = learner.critic_loss(tb, y)[0]
    expected = torch.autograd.grad(loss + l2_penalty(owner.params, 0.01), owner.params)
    plain = torch.autograd.grad(learner.critic_loss(tb, y)[0], owner.params)

    applied = {}
    step = owner.optimizer.step
    owner.optimizer.step = lambda: applied.update({id(p): p.grad.clone() for p in owner.params})
    owner.step(learner.critic_loss(tb, y)[0])
    owner.optimizer.step = step
    for p, e, g0 in zip(owner.params, expected, plain, strict=True):
        torch.testing.assert_close(applied[id(p)], e, rtol=1e-5, atol=1e-8)
        if p.dim() >= 2:
            torch.testing.assert_close(applied[id(p)] - g0, 0.01 * p.detach(), rtol=1e-4, atol=1e-8)
        else:
            torch.testing.assert_close(applied[id(p)], g0)
    conv = learner.networks.acting.trunk.convs.layers[0].weight
    assert any(p is conv for p in owner.params)
    assert l2_penalty(owner.params, 0.0) == 0.0


def test_soft_update_follows_eq_4_4(make_batch):
    rng = np.random.default_rng(0)
    learner = DDPGLearner(DDPGConfig(tau=0.05), SENSORS, device="cpu")
    learner.update(make_batch(SENSORS, 1, 64, rng))
    old_target = [p.clone() for p in learner.targets.parameters()]
    learner.update(make_batch(SENSORS, 1, 64, rng))
    for t, old, online in zip(
        learner.targets.parameters(), old_target, learner.networks.parameters(), strict=True
    ):
        torch.testing.assert_close(t, 0.95 * old + 0.05 * online, rtol=1e-5, atol=1e-7)
    assert learner.update_count == 2
