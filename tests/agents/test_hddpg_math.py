"""h-DDPG (§5.1-§5.3): eq 5.1-5.3, who updates which layer, update order, ε-greedy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numpy_nets import critic, grouped_actor, mlp, scaled_sensors

from agents.common.acting import HeldEpsilonGreedy, epsilon_greedy
from agents.common.schedules import performance_annealed
from agents.common.spec import ObsSpec
from agents.hddpg.acting import HDDPGPolicy
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.exploration import epsilon, ou_sigma
from agents.hddpg.learning import HDDPGLearner
from hddpg.errors import ConfigError

IMAGE = ObsSpec(frame_stack=4, image=True)
SENSORS = ObsSpec(frame_stack=4, image=False)


def test_meta_target_of_eq_5_2_and_basic_target_of_eq_4_2_by_hand(make_batch):
    rng = np.random.default_rng(0)
    config = HDDPGConfig(batch_size=6)
    learner = HDDPGLearner(config, SENSORS, device="cpu")
    learner.update(make_batch(SENSORS, 4, 8, rng))
    terminated = np.array([False, True, False, True, False, False])
    truncated = np.array([True, False, False, False, True, False])
    batch = make_batch(SENSORS, 4, 6, rng, terminated=terminated, truncated=truncated)
    y_meta, y_basic = learner.td_targets(batch.to_tensors(learner.device))

    t = learner.targets
    f = scaled_sensors(batch.next_sensors, config.sensor_scale)
    max_q = mlp(f, t.acting.meta_critic).max(axis=1)
    alive = (~terminated).astype(np.float64)
    np.testing.assert_allclose(
        y_meta.numpy(), batch.meta_reward + 0.99 * alive * max_q, rtol=1e-5, atol=1e-5
    )
    g_star = learner.target_actor()
    assert g_star == 1
    q_basic = critic(f, grouped_actor(f, g_star, t.acting.actors), t.basic_critic)
    np.testing.assert_allclose(
        y_basic.numpy(), batch.rewards + 0.9 * alive[:, None] * q_basic, rtol=1e-5, atol=1e-6
    )


def test_meta_loss_of_eq_5_1_uses_the_q_value_of_the_actor_that_acted(make_batch):
    rng = np.random.default_rng(0)
    learner = HDDPGLearner(HDDPGConfig(meta_l2=0.0), SENSORS, device="cpu")
    tb = make_batch(SENSORS, 4, 10, rng).to_tensors(learner.device)
    y_meta, _ = learner.td_targets(tb)
    maps = learner.networks.acting.shared_maps(tb.image)
    loss, q = learner.meta_critic_loss(tb, maps, y_meta)
    q_all = learner.networks.acting.meta_q(maps, tb.sensors)
    torch.testing.assert_close(q, q_all[torch.arange(10), tb.actor])
    torch.testing.assert_close(loss, ((q - y_meta) ** 2).mean())


def test_ownership_follows_section_5_2():
    learner = HDDPGLearner(HDDPGConfig(), IMAGE, device="cpu")
    for name, owners in learner.ownership().items():
        if name.startswith(("acting.shared_conv.", "acting.meta_critic.")):
            assert owners == ["meta_critic"], name
        elif name.startswith("acting.basic_mlpconv."):
            assert owners == ["basic_critic", "actors"], name
        elif name.startswith("basic_critic."):
            assert owners == ["basic_critic"], name
        else:
            assert name.startswith("acting.actors.") and owners == ["actors"], name


def test_update_gradients_reach_shared_conv_from_meta_only_and_mlpconv_from_basic_level_only(
    make_batch,
):
    """Autograd's own record of one update: which parameters get a gradient, how often,
    and in which order (basic critic, then actors, then the meta critic)."""
    rng = np.random.default_rng(0)
    learner = HDDPGLearner(HDDPGConfig(batch_size=8), IMAGE, device="cpu")
    seen: list[str] = []
    handles = [
        p.register_hook(lambda g, n=name: seen.append(n))
        for name, p in learner.networks.named_parameters()
    ]
    learner.update(make_batch(IMAGE, 4, 8, rng))
    for h in handles:
        h.remove()
    counts = {n: seen.count(n) for n, _ in learner.networks.named_parameters()}
    for name, count in counts.items():
        expected = 2 if name.startswith("acting.basic_mlpconv.") else 1
        assert count == expected, name
    first_meta = min(i for i, n in enumerate(seen) if n.startswith("acting.meta_critic."))
    last_basic = max(
        i for i, n in enumerate(seen) if n.startswith(("basic_critic.", "acting.actors."))
    )
    assert last_basic < first_meta, "the basic level updates before the meta critic"
    shared = [i for i, n in enumerate(seen) if n.startswith("acting.shared_conv.")]
    assert min(shared) > last_basic, "only the meta critic's step differentiates the shared conv"


@pytest.mark.parametrize(
    ("frozen", "moves", "stays"),
    [
        ({"meta_lr": 1e-12}, "acting.basic_mlpconv.", "acting.shared_conv."),
        ({"basic_lr": 1e-12, "actor_lr": 1e-12}, "acting.shared_conv.", "acting.basic_mlpconv."),
    ],
)
def test_freezing_an_optimiser_freezes_exactly_the_layers_it_owns(frozen, moves, stays, make_batch):
    rng = np.random.default_rng(0)
    learner = HDDPGLearner(HDDPGConfig(batch_size=8, **frozen), IMAGE, device="cpu")
    before = {n: p.detach().clone() for n, p in learner.networks.named_parameters()}
    learner.update(make_batch(IMAGE, 4, 8, rng))
    for n, p in learner.networks.named_parameters():
        delta = float((p.detach() - before[n]).abs().max())
        if n.startswith(stays):
            assert delta < 1e-9, n
        elif n.startswith(moves):
            assert delta > 1e-6, n


def test_actor_gradient_reaches_the_basic_mlpconv_through_the_actor_input(make_batch):
    rng = np.random.default_rng(0)
    learner = HDDPGLearner(HDDPGConfig(), IMAGE, device="cpu")
    tb = make_batch(IMAGE, 4, 4, rng).to_tensors(learner.device)
    maps = learner.networks.acting.shared_maps(tb.image)
    mlpconv = list(learner.networks.acting.basic_mlpconv.parameters())
    grads = torch.autograd.grad(learner.actor_losses(tb, maps).sum(), mlpconv)
    assert all(float(g.abs().sum()) > 0 for g in grads)


def test_eq_5_3_anneals_ou_sigma_per_actor_from_test_performance():
    p = [0.0, 0.5, 0.85, 0.9, 1.0, 1.3, -0.2]
    np.testing.assert_allclose(
        ou_sigma(p, 0.12, 0.021), [0.12, 0.06, 0.021, 0.021, 0.021, 0.021, 0.12]
    )
    assert ou_sigma([0.8], 0.12, 0.021)[0] == pytest.approx(0.024)
    learner = HDDPGLearner(HDDPGConfig(), SENSORS, device="cpu")
    assert learner.exploration(0).sigma == (0.12,) * 4
    learner.set_test_performance([0.0, 0.5, 0.95, 1.0])
    np.testing.assert_allclose(learner.exploration(0).sigma, [0.12, 0.06, 0.021, 0.021])


def test_actor_learning_rate_is_annealed_as_test_performance_improves():
    np.testing.assert_allclose(
        performance_annealed([0.0, 0.5, 0.95], 1e-4, 1e-5), [1e-4, 5e-5, 1e-5]
    )
    learner = HDDPGLearner(HDDPGConfig(), SENSORS, device="cpu")
    assert learner.actor_learning_rates() == [1e-4] * 4
    learner.set_test_performance([0.0, 0.5, 0.95, 1.0])
    np.testing.assert_allclose(learner.actor_learning_rates(), [1e-4, 5e-5, 1e-5, 1e-5])


def test_epsilon_is_annealed_linearly_from_1_to_0_1_then_held():
    assert epsilon(0, 1.0, 0.1, 100_000) == 1.0
    assert epsilon(50_000, 1.0, 0.1, 100_000) == pytest.approx(0.55)
    assert epsilon(100_000, 1.0, 0.1, 100_000) == pytest.approx(0.1)
    assert epsilon(10**7, 1.0, 0.1, 100_000) == pytest.approx(0.1)
    learner = HDDPGLearner(HDDPGConfig(), SENSORS, device="cpu")
    assert learner.exploration(5_000).epsilon == pytest.approx(0.775)  # of 20 000


def test_epsilon_greedy_is_greedy_at_0_and_uniform_at_1():
    rng = np.random.default_rng(0)
    q = np.array([0.1, 2.0, -1.0, 0.5])
    assert all(epsilon_greedy(q, 0.0, rng) == 1 for _ in range(100))
    picks = np.bincount([epsilon_greedy(q, 1.0, rng) for _ in range(8000)], minlength=4)
    assert np.all(np.abs(picks / 8000 - 0.25) < 0.03)
    picks = np.bincount([epsilon_greedy(q, 0.4, rng) for _ in range(8000)], minlength=4)
    assert picks[1] / 8000 == pytest.approx(0.6 + 0.1, abs=0.03)


def test_policy_picks_the_meta_critics_best_actor_when_not_exploring():
    rng = np.random.default_rng(0)
    policy = HDDPGPolicy(HDDPGConfig(), IMAGE)
    for _ in range(5):
        obs = {
            "image": rng.integers(0, 256, (4, 64, 64), dtype=np.uint8),
            "sensors": rng.uniform(0, 5, 6).astype(np.float32),
        }
        best = int(np.argmax(policy.meta_q(obs)))
        assert policy.act(obs, explore=False).actor == best
        policy.set_exploration(epsilon=1.0)
        chosen = {policy.act(obs, explore=True).actor for _ in range(60)}
        assert chosen == {0, 1, 2, 3}
        policy.set_exploration(epsilon=0.0)
        assert policy.act(obs, explore=True).actor == best
        assert policy.act(obs, explore=False, actor=2).actor == 2


def test_hddpg_defaults_use_balanced_batches():
    assert HDDPGConfig().balanced and HDDPGConfig().batch_size == 64


def test_held_epsilon_greedy_is_plain_epsilon_greedy_at_hold_1():
    q = np.array([0.1, 2.0, -1.0, 0.5])
    plain, held = np.random.default_rng(3), np.random.default_rng(3)
    choice = HeldEpsilonGreedy(1)
    for eps in [0.0, 0.3, 1.0, 0.7] * 50:
        assert choice.choose(q, eps, held) == epsilon_greedy(q, eps, plain)


def test_held_epsilon_greedy_keeps_an_exploratory_pick_for_hold_steps():
    rng = np.random.default_rng(0)
    q = np.array([0.1, 2.0, -1.0, 0.5])
    choice = HeldEpsilonGreedy(5)
    picks = [choice.choose(q, 1.0, rng) for _ in range(40)]
    runs = [picks[i : i + 5] for i in range(0, 40, 5)]
    assert all(len(set(r)) == 1 for r in runs)  # each draw lasts exactly 5 steps
    assert len({r[0] for r in runs}) > 1
    choice.choose(q, 1.0, rng)  # a new pick, held 4 more steps ...
    choice.reset()  # ... until the episode ends
    assert choice.choose(q, 0.0, rng) == 1
    # greedy choices are not held; ε = 0 ends a held pick
    choice.choose(q, 1.0, rng)
    assert choice.choose(q, 0.0, rng) == 1


def test_hddpg_policy_holds_exploratory_choices_within_an_episode_only():
    obs = {
        "image": np.zeros((4, 64, 64), dtype=np.uint8),
        "sensors": np.ones(6, dtype=np.float32),
    }
    policy = HDDPGPolicy(HDDPGConfig(meta_explore_hold=10), IMAGE)
    policy.set_exploration(epsilon=1.0)
    episodes = []
    for _ in range(6):
        policy.begin_episode()
        episodes.append([policy.act(obs, explore=True).actor for _ in range(10)])
    assert all(len(set(e)) == 1 for e in episodes)
    assert len({e[0] for e in episodes}) > 1
    with pytest.raises(ConfigError, match="meta_explore_hold"):
        HDDPGConfig(meta_explore_hold=0)


# -- arms of the meta-level A/B study (off by default) ------------------------------------


def test_double_dqn_meta_target_values_the_online_critics_choice_with_the_target(make_batch):
    rng = np.random.default_rng(0)
    config = HDDPGConfig(batch_size=6, meta_double=True)
    learner = HDDPGLearner(config, SENSORS, device="cpu")
    learner.update(make_batch(SENSORS, 4, 8, rng))
    with torch.no_grad():  # make the online and target critics disagree on the best actor
        learner.networks.acting.meta_critic.layers[-1].bias.copy_(torch.tensor([0, 0, 5.0, 0]))
    terminated = np.array([False, True, False, True, False, False])
    batch = make_batch(SENSORS, 4, 6, rng, terminated=terminated)
    y_meta, _ = learner.td_targets(batch.to_tensors(learner.device))

    f = scaled_sensors(batch.next_sensors, config.sensor_scale)
    g_star = mlp(f, learner.networks.acting.meta_critic).argmax(axis=1)
    assert (g_star == 2).all()
    target_q = mlp(f, learner.targets.acting.meta_critic)
    assert (target_q.argmax(axis=1) != 2).any()  # the plain max would value another actor
    alive = (~terminated).astype(np.float64)
    np.testing.assert_allclose(
        y_meta.numpy(),
        batch.meta_reward + 0.99 * alive * target_q[np.arange(6), g_star],
        rtol=1e-5,
        atol=1e-5,
    )


def test_meta_tau_moves_the_target_meta_critic_at_its_own_rate_and_the_rest_at_tau():
    learner = HDDPGLearner(HDDPGConfig(meta_tau=0.1), IMAGE, device="cpu")
    with torch.no_grad():
        for p in learner.networks.parameters():
            p.add_(1.0)  # online = target + 1 everywhere
    before = {n: p.clone() for n, p in learner.targets.named_parameters()}
    learner._soft_update(learner.config.tau)
    for name, p in learner.targets.named_parameters():
        rate = 0.1 if name.startswith("acting.meta_critic.") else 0.001
        torch.testing.assert_close(p, before[name] + rate, rtol=0, atol=1e-6)


def test_meta_gradient_clipping_scales_the_td_gradient_to_the_global_norm():
    from agents.common.optim import Owner

    w = torch.nn.Parameter(torch.zeros(3))
    sgd = Owner("w", [("w", w)], 1.0, optimizer=lambda ps: torch.optim.SGD(ps, lr=1.0))
    sgd.clip_norm = 2.0
    sgd.step((torch.tensor([3.0, 4.0, 0.0]) * w).sum())  # gradient (3, 4, 0), norm 5
    torch.testing.assert_close(w.detach(), torch.tensor([-1.2, -1.6, 0.0]), rtol=0, atol=1e-5)
    sgd.step((torch.tensor([0.3, 0.4, 0.0]) * w).sum())  # norm 0.5 < 2: untouched
    torch.testing.assert_close(w.detach(), torch.tensor([-1.5, -2.0, 0.0]), rtol=0, atol=1e-5)
    owners = HDDPGLearner(HDDPGConfig(meta_grad_clip=10.0), IMAGE, device="cpu").owners
    assert owners["meta_critic"].clip_norm == 10.0 and owners["basic_critic"].clip_norm is None


def test_ez_greedy_holds_each_exploratory_pick_for_a_zeta_drawn_duration():
    q = np.array([0.0, 1.0, 0.0, 0.0])
    choice, rng = HeldEpsilonGreedy(zeta=2.0), np.random.default_rng(3)
    picks = [choice.choose(q, 1.0, rng) for _ in range(400)]
    mirror, expected = np.random.default_rng(3), []
    while len(expected) < 400:  # the same draws: coin, actor, duration
        mirror.random()
        g = int(mirror.integers(4))
        expected += [g] * int(mirror.zipf(2.0))
    assert picks == expected[:400]
    with pytest.raises(ConfigError, match="meta_explore_zeta"):
        HDDPGConfig(meta_explore_zeta=2.0, meta_explore_hold=10)
    with pytest.raises(ConfigError, match="meta_explore_zeta"):
        HDDPGConfig(meta_explore_zeta=1.0)
    with pytest.raises(ConfigError, match="meta_tau"):
        HDDPGConfig(meta_tau=1.5)


def test_a_switch_margin_keeps_the_skill_in_use_until_another_is_better_by_more():
    rng = np.random.default_rng(0)
    choice = HeldEpsilonGreedy(switch_margin=0.5)
    assert choice.choose(np.array([1.0, 0.0, 0.0, 0.0]), 0.0, rng) == 0  # nothing in use
    assert choice.choose(np.array([1.0, 1.4, 0.0, 0.0]), 0.0, rng) == 0  # 0.4 ≤ margin
    assert choice.choose(np.array([1.0, 1.5, 0.0, 0.0]), 0.0, rng) == 0  # exactly the margin
    assert choice.choose(np.array([1.0, 1.6, 0.0, 0.0]), 0.0, rng) == 1  # better by more
    assert choice.choose(np.array([1.3, 1.0, 0.0, 0.0]), 0.0, rng) == 1  # now 1 is in use
    explored = choice.choose(np.zeros(4), 1.0, rng)  # an exploratory pick is in use too
    q = np.full(4, 0.3)
    q[explored] = 0.0
    assert choice.choose(q, 0.0, rng) == explored
    choice.reset()  # a new episode: the plain argmax again
    assert choice.choose(np.array([0.0, 0.0, 0.2, 0.0]), 0.0, rng) == 2
    plain = HeldEpsilonGreedy()  # no margin: Algorithm 5.1's argmax every step
    assert [plain.choose(np.array(q), 0.0, rng) for q in ([1, 0], [1, 1.01], [1, 0])] == [0, 1, 0]
    policy = HDDPGPolicy(HDDPGConfig(meta_switch_margin=0.25), SENSORS)
    assert policy.choice.switch_margin == 0.25
    with pytest.raises(ConfigError, match="meta_switch_margin"):
        HDDPGConfig(meta_switch_margin=-0.1)


def test_advantage_learning_lowers_the_meta_target_by_alpha_times_the_acted_choices_gap(
    make_batch,
):
    """Bellemare et al. 2016: y = r + γ·max Q'(s', ·) − α·(max Q'(s, ·) − Q'(s, g_t))."""
    rng = np.random.default_rng(0)
    plain = HDDPGLearner(HDDPGConfig(batch_size=8), SENSORS, device="cpu")
    plain.update(make_batch(SENSORS, 4, 8, rng))
    gapped = HDDPGLearner(HDDPGConfig(batch_size=8, meta_advantage_alpha=0.9), SENSORS, "cpu")
    gapped.load_state_dict(plain.state_dict())
    tb = make_batch(SENSORS, 4, 8, rng).to_tensors(plain.device)
    y_plain, y_basic = plain.td_targets(tb)
    y_gapped, y_basic_gapped = gapped.td_targets(tb)

    q_now = mlp(scaled_sensors(tb.sensors.numpy(), HDDPGConfig().sensor_scale),
                plain.targets.acting.meta_critic)  # fmt: skip
    gap = q_now.max(axis=1) - q_now[np.arange(8), tb.actor.numpy()]
    assert gap.max() > 0.0  # the batch has acted choices that were not the target's best
    np.testing.assert_allclose(y_gapped.numpy(), y_plain.numpy() - 0.9 * gap, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(y_basic_gapped, y_basic)  # the basic level is untouched
    with pytest.raises(ConfigError, match="meta_advantage_alpha"):
        HDDPGConfig(meta_advantage_alpha=1.5)


def _with_n_step(batch, rewards, steps, terminated, next_sensors):
    """``batch`` with ``Batch.n_step`` columns (image-free), as replay would hand them."""
    from dataclasses import replace

    from agents.common.batch import NStep

    n_step = NStep(
        meta_rewards=np.asarray(rewards, np.float32),
        steps=np.asarray(steps, np.int64),
        terminated=np.asarray(terminated, np.bool_),
        next_image=None,
        next_sensors=np.asarray(next_sensors, np.float32),
    )
    return replace(batch, n_step=n_step)


def test_n_step_meta_target_discounts_each_reward_and_bootstraps_after_the_last(make_batch):
    """y_m = Σ_{i<n'} γ^i r_t+i + γ^n'·(1 − terminated)·max_g Q'_m(s_t+n', g), per row."""
    rng = np.random.default_rng(0)
    config = HDDPGConfig(batch_size=4, meta_n_step=3)
    learner = HDDPGLearner(config, SENSORS, device="cpu")
    warm = make_batch(SENSORS, 4, 4, rng)
    learner.update(_with_n_step(warm, np.zeros((4, 3)), [1] * 4, [False] * 4, rng.random((4, 6))))
    rewards = np.array([[1.0, -0.01, 10.0], [-0.01, 0.0, 0.0], [-0.01, -5.0, 0.0], [2.0, 3.0, 4.0]])
    steps, terminated = [3, 1, 2, 3], [False, False, True, False]
    ends = rng.random((4, 6)).astype(np.float32)
    batch = _with_n_step(make_batch(SENSORS, 4, 4, rng), rewards, steps, terminated, ends)
    y_meta, y_basic = learner.td_targets(batch.to_tensors(learner.device))

    max_q = mlp(scaled_sensors(ends, config.sensor_scale), learner.targets.acting.meta_critic)
    g = 0.99
    expected = [
        1.0 - 0.01 * g + 10.0 * g**2 + g**3 * max_q[0].max(),
        -0.01 + g * max_q[1].max(),
        -0.01 - 5.0 * g,  # the episode ended in a crash: no bootstrap
        2.0 + 3.0 * g + 4.0 * g**2 + g**3 * max_q[3].max(),
    ]
    np.testing.assert_allclose(y_meta.numpy(), expected, rtol=1e-5, atol=1e-5)
    one_step = HDDPGLearner(HDDPGConfig(batch_size=4), SENSORS, device="cpu")
    one_step.load_state_dict(learner.state_dict())
    _, y_basic_one = one_step.td_targets(batch.to_tensors(learner.device))
    torch.testing.assert_close(y_basic, y_basic_one)  # the basic level stays one-step


def test_an_n_step_target_of_one_step_is_the_one_step_target_bit_for_bit(make_batch):
    rng = np.random.default_rng(1)
    plain = HDDPGLearner(HDDPGConfig(batch_size=8), SENSORS, device="cpu")
    plain.update(make_batch(SENSORS, 4, 8, rng))
    n_step = HDDPGLearner(HDDPGConfig(batch_size=8, meta_n_step=3), SENSORS, device="cpu")
    n_step.load_state_dict(plain.state_dict())
    batch = make_batch(SENSORS, 4, 8, rng, terminated=np.arange(8) % 3 == 0)
    rewards = np.zeros((8, 3))
    rewards[:, 0] = batch.meta_reward
    chained = _with_n_step(batch, rewards, [1] * 8, batch.terminated, batch.next_sensors)
    y_plain, _ = plain.td_targets(batch.to_tensors(plain.device))
    y_chained, _ = n_step.td_targets(chained.to_tensors(plain.device))
    assert torch.equal(y_plain, y_chained)


def test_n_step_settings_are_checked():
    with pytest.raises(ConfigError, match="meta_n_step"):
        HDDPGConfig(meta_n_step=0)
    with pytest.raises(ConfigError, match="meta_n_step"):
        HDDPGConfig(meta_n_step=21)
    with pytest.raises(ConfigError, match="meta_n_step"):
        HDDPGConfig(meta_n_step=2.5)  # type: ignore[arg-type]


def test_an_n_step_learner_refuses_a_batch_without_its_chains(make_batch):
    from agents.common.batch import BatchError

    learner = HDDPGLearner(HDDPGConfig(batch_size=4, meta_n_step=3), SENSORS, device="cpu")
    with pytest.raises(BatchError, match="n_step"):
        learner.update(make_batch(SENSORS, 4, 4, np.random.default_rng(0)))
    batch = make_batch(SENSORS, 4, 4, np.random.default_rng(0))
    bad = _with_n_step(batch, np.zeros((4, 3)), [0, 1, 1, 1], [False] * 4, np.zeros((4, 6)))
    with pytest.raises(BatchError, match="steps"):
        learner.update(bad)
