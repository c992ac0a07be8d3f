"""multi-DDPG (§4.2): eq 4.1-4.3, the iterated target actor, actor independence."""

from __future__ import annotations

import copy

import numpy as np
import torch
from numpy_nets import critic, grouped_actor, scaled_sensors

from agents.common.spec import ObsSpec
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.learning import MultiDDPGLearner

SENSORS = ObsSpec(frame_stack=3, image=False)
IMAGE = ObsSpec(frame_stack=3, image=True)


def test_y_g_of_eq_4_2_by_hand_with_the_target_actor_chosen_in_turn(make_batch):
    rng = np.random.default_rng(0)
    config = MultiDDPGConfig(n_actors=3, gamma=0.9, batch_size=5)
    learner = MultiDDPGLearner(config, SENSORS, device="cpu")
    terminated = np.array([False, True, False, False, True])
    truncated = np.array([True, False, False, True, True])
    for k in range(4):
        batch = make_batch(SENSORS, 3, 5, rng, terminated=terminated, truncated=truncated)
        tb = batch.to_tensors(learner.device)
        g_star = k % 3
        assert learner.target_actor() == g_star
        y = learner.td_targets(tb).numpy()

        t = learner.targets
        f = scaled_sensors(batch.next_sensors, config.sensor_scale)
        a_next = grouped_actor(f, g_star, t.acting.actors)  # one target actor for all g
        q_next = critic(f, a_next, t.critic)  # (B, G)
        expected = batch.rewards + 0.9 * (~terminated)[:, None] * q_next
        np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-6)
        # truncated-only transitions (0, 3) bootstrap; terminated ones (1, 4) do not
        np.testing.assert_allclose(y[[1, 4]], batch.rewards[[1, 4]])
        assert np.all(np.abs(y[[0, 3]] - batch.rewards[[0, 3]]) > 0)
        learner.update(batch)


def test_own_target_ablation_bootstraps_each_head_with_its_own_actor(make_batch):
    rng = np.random.default_rng(0)
    config = MultiDDPGConfig(n_actors=3, target_actor="own")
    learner = MultiDDPGLearner(config, SENSORS, device="cpu")
    learner.update(make_batch(SENSORS, 3, 8, rng))
    batch = make_batch(SENSORS, 3, 5, rng)
    y = learner.td_targets(batch.to_tensors(learner.device)).numpy()
    t = learner.targets
    f = scaled_sensors(batch.next_sensors, config.sensor_scale)
    alive = (~batch.terminated).astype(np.float64)
    for g in range(3):
        q_g = critic(f, grouped_actor(f, g, t.acting.actors), t.critic)[:, g]
        expected = batch.rewards[:, g] + 0.9 * alive * q_g
        np.testing.assert_allclose(y[:, g], expected, rtol=1e-5, atol=1e-6)


def test_critic_loss_is_the_sum_over_tasks_of_squared_errors_eq_4_1(make_batch):
    rng = np.random.default_rng(0)
    learner = MultiDDPGLearner(MultiDDPGConfig(critic_l2=0.0), SENSORS, device="cpu")
    tb = make_batch(SENSORS, 3, 8, rng).to_tensors(learner.device)
    y = learner.td_targets(tb)
    loss, q, _ = learner.critic_loss(tb, y)
    expected = ((q - y) ** 2).sum(dim=1).mean()
    torch.testing.assert_close(loss, expected)
    assert q.shape == (8, 3)


def test_actor_g_gradient_is_exactly_zero_on_every_other_actor(make_batch):
    rng = np.random.default_rng(0)
    learner = MultiDDPGLearner(MultiDDPGConfig(n_actors=4), IMAGE, device="cpu")
    tb = make_batch(IMAGE, 4, 4, rng).to_tensors(learner.device)
    features = learner.networks.acting.trunk(tb.image, tb.sensors)
    actor_params = list(learner.networks.acting.actors.parameters())
    for g in range(4):
        per_actor = learner.actor_losses(features)
        grads = torch.autograd.grad(per_actor[g], actor_params)
        for grad in grads:
            others = torch.cat([grad[:g], grad[g + 1 :]])
            assert torch.count_nonzero(others) == 0
            assert torch.count_nonzero(grad[g]) > 0


def test_grouped_actor_update_equals_separate_actor_updates(make_batch):
    """Stepping the stacked actors once == Algorithm 4.1's loop over actors."""
    rng = np.random.default_rng(0)
    learner = MultiDDPGLearner(MultiDDPGConfig(n_actors=3), SENSORS, device="cpu")
    tb = make_batch(SENSORS, 3, 16, rng).to_tensors(learner.device)
    features = learner.networks.acting.trunk(tb.image, tb.sensors)
    params = list(learner.networks.acting.actors.parameters())
    together = torch.autograd.grad(learner.actor_losses(features).sum(), params)
    for g in range(3):
        alone = torch.autograd.grad(learner.actor_losses(features)[g], params)
        for t, a in zip(together, alone, strict=True):
            torch.testing.assert_close(t[g], a[g])


def test_incompetent_reward_changes_no_other_actor_update_given_the_critic(make_batch):
    """§4.6: the random reward of the last (incompetent) actor enters only y_G and the
    critic's output neuron G; each other actor's update reads only its own neuron (eq 4.3)."""
    rng = np.random.default_rng(0)
    config = MultiDDPGConfig(n_actors=4)
    learner = MultiDDPGLearner(config, SENSORS, device="cpu")
    batch = make_batch(SENSORS, 4, 32, rng)
    rewards = batch.rewards.copy()
    rewards[:, 3] = rng.integers(0, 2, 32)
    other = type(batch)(**{**batch.__dict__, "rewards": rewards})
    tb, tb_other = (b.to_tensors(learner.device) for b in (batch, other))

    y, y_other = learner.td_targets(tb), learner.td_targets(tb_other)
    torch.testing.assert_close(y[:, :3], y_other[:, :3])
    # the critic's gradient on output neurons 0..2 ignores the incompetent reward
    out = learner.networks.critic.out
    g1 = torch.autograd.grad(learner.critic_loss(tb, y)[0], [out.weight, out.bias])
    g2 = torch.autograd.grad(learner.critic_loss(tb_other, y_other)[0], [out.weight, out.bias])
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(a[:3], b[:3])
        assert not torch.allclose(a[3], b[3])

    # an incompetent neuron trained to anything leaves the other actors' updates unchanged
    features = learner.networks.acting.trunk(tb.image, tb.sensors)
    params = list(learner.networks.acting.actors.parameters())
    before = torch.autograd.grad(learner.actor_losses(features).sum(), params)
    with torch.no_grad():
        out.weight[3].normal_()
        out.bias[3].fill_(5.0)
    after = torch.autograd.grad(learner.actor_losses(features).sum(), params)
    for b, a in zip(before, after, strict=True):
        torch.testing.assert_close(b[:3], a[:3], rtol=0, atol=0)
        assert not torch.equal(b[3], a[3])


def test_per_actor_learning_rate_scales_each_actor_step_exactly(make_batch):
    rng = np.random.default_rng(0)
    config = MultiDDPGConfig(n_actors=3, actor_lr_annealing=True, actor_lr_min=1e-5)
    full = MultiDDPGLearner(config, SENSORS, device="cpu")
    annealed = copy.deepcopy(full)
    annealed.set_test_performance([0.0, 0.5, 1.0])
    np.testing.assert_allclose(annealed.actor_learning_rates(), [1e-4, 5e-5, 1e-5], rtol=1e-6)
    start = [p.detach().clone() for p in full.networks.acting.actors.parameters()]
    batch = make_batch(SENSORS, 3, 16, rng)
    full.update(batch)
    annealed.update(batch)
    full_params = full.networks.acting.actors.parameters()
    annealed_params = annealed.networks.acting.actors.parameters()
    for p0, pf, pa in zip(start, full_params, annealed_params, strict=True):
        for g, s in enumerate([1.0, 0.5, 0.1]):
            # float32 parameters of ~0.1 resolve steps of ~1e-4 to ~1e-8
            torch.testing.assert_close(pa[g] - p0[g], s * (pf[g] - p0[g]), rtol=0, atol=3e-8)


def test_the_conv_part_is_shared_and_updated_by_the_critic_only():
    learner = MultiDDPGLearner(MultiDDPGConfig(), IMAGE, device="cpu")
    for name, owners in learner.ownership().items():
        if name.startswith("acting.actors."):
            assert owners == ["actors"]
        else:
            assert owners == ["critic"], name
    kinds = [type(m).__name__ for m in learner.networks.acting.trunk.convs.layers]
    assert kinds == ["MlpConv", "Conv2d", "MlpConv"]


def test_conv_lr_gives_the_conv_stack_and_only_it_its_own_learning_rate():
    default = MultiDDPGLearner(MultiDDPGConfig(), IMAGE, device="cpu").owners["critic"]
    assert set(default.lrs) == {1e-3}  # Table 4-1: one critic lr for the whole critic
    owner = MultiDDPGLearner(MultiDDPGConfig(conv_lr=1e-4), IMAGE, device="cpu").owners["critic"]
    rates = dict(zip(owner.names, owner.lrs, strict=True))
    convs = {n for n in rates if n.startswith("acting.trunk.convs.")}
    assert convs and all(rates[n] == 1e-4 for n in convs)
    assert all(r == 1e-3 for n, r in rates.items() if n not in convs)
    groups = {g["lr"]: len(g["params"]) for g in owner.optimizer.param_groups}
    assert groups == {1e-3: len(rates) - len(convs), 1e-4: len(convs)}
