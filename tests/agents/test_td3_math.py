"""TD3 (Fujimoto et al. 2018): the clipped double-Q target with target policy smoothing,
the twin critics' loss, delayed actor and target updates — against hand computations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numpy_nets import critic, mlp, scaled_sensors

from agents.common.spec import ObsSpec
from agents.registry import ALGORITHMS
from agents.td3.config import TD3Config
from agents.td3.learning import TD3Learner
from hddpg.errors import ConfigError

IMAGE = ObsSpec(frame_stack=3, image=True)
SENSORS = ObsSpec(frame_stack=3, image=False)


def test_td_target_is_the_smaller_twin_at_the_smoothed_clipped_target_action(make_batch):
    rng = np.random.default_rng(0)
    config = TD3Config(batch_size=8, task_index=1, gamma=0.99, policy_delay=1)
    learner = TD3Learner(config, SENSORS, device="cpu")
    learner.update(make_batch(SENSORS, 3, 8, rng))  # targets now differ from the online nets
    with torch.no_grad():  # the target actor near +1 in its first action dimension, and
        learner.targets.acting.actor.layers[-1].bias[0] += 3.0  # the first target critic
        learner.targets.critic.out.weight.mul_(300.0)  # spread to both sides of the second
        learner.targets.critic.out.bias.add_(1.7)
    terminated = np.array([True, False, False, False, True, False, False, False])
    batch = make_batch(SENSORS, 3, 8, rng, terminated=terminated)
    noise = np.array(
        [[0.1, -0.2], [0.9, -0.7], [-0.3, 0.45], [0.6, 0.0], [0.0, 0.0], [-2.0, 3.0],
         [0.2, -0.1], [0.05, 0.3]], dtype=np.float32,
    )  # fmt: skip

    y = learner.td_target(batch.to_tensors(learner.device), torch.from_numpy(noise)).numpy()

    t = learner.targets
    f = scaled_sensors(batch.next_sensors, config.sensor_scale)
    mu = np.tanh(mlp(f, t.acting.actor))
    a = np.clip(mu + np.clip(noise, -0.5, 0.5), -1.0, 1.0)
    q1, q2 = critic(f, a, t.critic)[:, 0], critic(f, a, t.critic2)[:, 0]
    r = batch.rewards[:, 1]
    expected = r + 0.99 * (~terminated) * np.minimum(q1, q2)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-6)
    # the case is one that tells: each twin is the smaller on some rows, the noise clip
    # and the action clip both bind
    assert (q1 < q2).any() and (q2 < q1).any()
    assert (np.abs(noise) > 0.5).any() and (mu + np.clip(noise, -0.5, 0.5) > 1.0).any()
    unclipped = r + 0.99 * (~terminated) * np.minimum(
        critic(f, np.clip(mu + noise, -1, 1), t.critic)[:, 0],
        critic(f, np.clip(mu + noise, -1, 1), t.critic2)[:, 0],
    )
    assert not np.allclose(y, unclipped, rtol=1e-5, atol=1e-6)


def test_the_smoothing_noise_is_sigma_tilde_times_a_normal_draw_from_the_learners_generator(
    make_batch,
):
    learner = TD3Learner(TD3Config(target_noise=0.3), SENSORS, device="cpu")
    tb = make_batch(SENSORS, 1, 4, np.random.default_rng(0)).to_tensors(learner.device)
    state = learner.rng.get_state()
    y = learner.td_target(tb)
    generator = torch.Generator()
    generator.set_state(state)
    eps = torch.randn((4, 2), generator=generator)
    torch.testing.assert_close(y, learner.td_target(tb, 0.3 * eps))
    big = learner.smoothing_noise(torch.Size((20_000, 2)))
    assert float(big.std()) == pytest.approx(0.3, rel=0.03)


def test_both_critics_regress_on_the_one_target_and_share_one_optimiser(make_batch):
    rng = np.random.default_rng(0)
    config = TD3Config(batch_size=6)
    learner = TD3Learner(config, SENSORS, device="cpu")
    batch = make_batch(SENSORS, 1, 6, rng)
    tb = batch.to_tensors(learner.device)
    y = learner.td_target(tb)
    loss, q1, _ = learner.critic_loss(tb, y)

    net = learner.networks
    f = scaled_sensors(batch.sensors, config.sensor_scale)
    a = batch.action / config.action_max
    h1, h2 = critic(f, a, net.critic)[:, 0], critic(f, a, net.critic2)[:, 0]
    yy = y.numpy().astype(np.float64)
    expected = np.mean((h1 - yy) ** 2) + np.mean((h2 - yy) ** 2)
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-5)
    np.testing.assert_allclose(q1.detach().numpy(), h1, rtol=1e-5, atol=1e-6)
    owners = learner.ownership()
    for name, owned in owners.items():
        if name.startswith(("critic.", "critic2.")):
            assert owned == ["critic"], name
        elif name.startswith("acting.actor."):
            assert owned == ["actor"], name


def test_the_actor_and_every_target_move_only_on_every_d_th_update(make_batch):
    rng = np.random.default_rng(0)
    learner = TD3Learner(TD3Config(batch_size=16, policy_delay=2, tau=0.05), SENSORS, device="cpu")
    net = learner.networks

    def snapshot(module):
        return [p.detach().clone() for p in module.parameters()]

    for n in range(1, 5):
        actor, critics = snapshot(net.acting.actor), snapshot(net.critic) + snapshot(net.critic2)
        targets = snapshot(learner.targets)
        out = learner.update(make_batch(SENSORS, 1, 16, rng))
        moved = [
            not torch.equal(a, b) for a, b in zip(actor, snapshot(net.acting.actor), strict=True)
        ]
        assert all(moved) == (n % 2 == 0) and any(moved) == (n % 2 == 0), n
        now = snapshot(net.critic) + snapshot(net.critic2)
        assert all(not torch.equal(a, b) for a, b in zip(critics, now, strict=True)), n
        if n % 2 == 0:  # eq 4.4 on the actor's and both critics' targets
            for old, t, o in zip(
                targets, learner.targets.parameters(), net.parameters(), strict=True
            ):
                torch.testing.assert_close(t, 0.95 * old + 0.05 * o, rtol=1e-5, atol=1e-7)
        else:
            assert all(
                torch.equal(a, b) for a, b in zip(targets, snapshot(learner.targets), strict=True)
            )
        assert ("actor_loss" in out) == (n >= 2) and learner.update_count == n


def test_the_actor_follows_q1_alone_through_the_action(make_batch):
    """The actor's loss is −mean Q1(s, μ(s)) (Fujimoto's Algorithm 1): Q2 gets no gradient
    from it and the gradient is ∇_a Q1 · ∇_θ μ, as DDPG's eq 2.20."""
    rng = np.random.default_rng(0)
    learner = TD3Learner(TD3Config(sharing="co_trained"), IMAGE, device="cpu")
    tb = make_batch(IMAGE, 1, 4, rng).to_tensors(learner.device)
    net = learner.networks
    features = net.critic_features(tb.image, tb.sensors)
    loss = learner.actor_loss(tb, features)
    mu = net.acting(tb.image, tb.sensors)
    expected = -net.critic(net.critic_features(tb.image, tb.sensors), mu).mean()
    torch.testing.assert_close(loss, expected)
    grads = torch.autograd.grad(loss, list(net.critic2.parameters()), allow_unused=True)
    assert all(g is None or float(g.abs().sum()) == 0.0 for g in grads)


def test_td3_is_registered_as_one_actor_on_a_chosen_reward_and_ddpg_refuses_its_config():
    td3, ddpg = ALGORITHMS["td3"], ALGORITHMS["ddpg"]
    assert td3.label == "TD3" and td3.tests is not None
    assert td3.tests_compound(TD3Config(reward="meta")) and not td3.tests_basic(
        TD3Config(reward="meta")
    )
    assert (
        td3.tests_basic(TD3Config()) and td3.make_learner(TD3Config(), SENSORS).algorithm == "td3"
    )
    with pytest.raises(ConfigError, match=r"^agent: ddpg takes a DDPGConfig, got a TD3Config$"):
        ddpg.make_learner(TD3Config(), SENSORS)


@pytest.mark.parametrize(
    ("key", "value"), [("policy_delay", 0), ("policy_delay", 1.5), ("target_noise", -0.1)]
)
def test_bad_td3_settings_fail_in_one_line_naming_the_key(key, value):
    with pytest.raises(ConfigError, match=rf"^TD3Config\.{key}: expected"):
        TD3Config(**{key: value})
