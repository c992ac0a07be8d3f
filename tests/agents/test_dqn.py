"""DQN baseline (§5.8): the fixed skills, its target, hard target copies, ε-greedy acting."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numpy_nets import mlp, scaled_sensors

from agents.common.spec import ObsSpec
from agents.dqn.acting import DQNPolicy
from agents.dqn.config import FIXED_ACTIONS, DQNConfig
from agents.dqn.learning import DQNLearner
from agents.registry import algorithm

SENSORS = ObsSpec(frame_stack=4, image=False)


def test_fixed_skills_are_the_thesis_values_in_thesis_units():
    np.testing.assert_array_equal(
        FIXED_ACTIONS,
        np.array([[1.18, 1.18], [-1.18, -1.18], [-0.29, 0.89], [0.89, -0.29]], np.float32),
    )
    assert FIXED_ACTIONS.dtype == np.float32


def test_td_target_is_max_over_skills_of_the_target_network(make_batch):
    rng = np.random.default_rng(0)
    config = DQNConfig()
    learner = DQNLearner(config, SENSORS, device="cpu")
    terminated = np.array([True, False, False, False])
    batch = make_batch(
        SENSORS, 4, 4, rng, terminated=terminated, truncated=np.array([0, 1, 0, 1], bool)
    )
    y = learner.td_target(batch.to_tensors(learner.device)).numpy()
    f = scaled_sensors(batch.next_sensors, config.sensor_scale)
    q_next = mlp(f, learner.targets.acting.q).max(axis=1)
    np.testing.assert_allclose(
        y, batch.meta_reward + 0.99 * (~terminated) * q_next, rtol=1e-5, atol=1e-6
    )


def test_target_network_is_copied_every_target_update_period_updates(make_batch):
    rng = np.random.default_rng(0)
    learner = DQNLearner(DQNConfig(target_update_period=3, batch_size=8), SENSORS, device="cpu")
    initial = [p.clone() for p in learner.targets.parameters()]
    for k in range(1, 4):
        learner.update(make_batch(SENSORS, 4, 8, rng))
        same = all(
            torch.equal(a, b) for a, b in zip(initial, learner.targets.parameters(), strict=True)
        )
        assert same == (k < 3)
    for t, o in zip(learner.targets.parameters(), learner.networks.parameters(), strict=True):
        assert torch.equal(t, o)


def test_policy_returns_the_chosen_fixed_skill_and_its_index():
    rng = np.random.default_rng(0)
    policy = DQNPolicy(DQNConfig(), SENSORS)
    obs = {"sensors": rng.uniform(0, 5, 6).astype(np.float32)}
    greedy = policy.act(obs, explore=False)
    np.testing.assert_array_equal(greedy.action, FIXED_ACTIONS[greedy.actor])
    policy.set_exploration(epsilon=1.0)
    assert {policy.act(obs, explore=True).actor for _ in range(80)} == {0, 1, 2, 3}
    policy.set_exploration(epsilon=0.0)
    assert policy.act(obs, explore=True).actor == greedy.actor
    assert policy.act(obs, explore=False, actor=3).actor == 3


@pytest.mark.parametrize("name", ["dqn", "hddpg"])
def test_a_policy_choosing_by_value_reports_its_values_and_none_when_forced(name):
    spec = algorithm(name)
    policy = spec.make_policy(spec.config_cls(), SENSORS)
    obs = {"sensors": np.random.default_rng(0).uniform(0, 5, 6).astype(np.float32)}
    chosen = policy.act(obs, explore=False)
    assert chosen.values is not None and chosen.values.shape == (4,)
    assert chosen.actor == int(np.argmax(chosen.values))
    assert policy.act(obs, explore=False, actor=2).values is None


def test_exploration_epsilon_follows_the_adapted_dqn_schedule():
    learner = DQNLearner(DQNConfig(), SENSORS, device="cpu")
    assert learner.exploration(0).epsilon == 1.0
    assert abs(learner.exploration(100_000).epsilon - 0.1) < 1e-12
    assert learner.exploration(0).sigma is None
