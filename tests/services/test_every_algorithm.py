"""Every algorithm goes through the same service pieces: a simulator's env, policy and
recorder feed the learner core's replay, it updates, its weights load into the policy,
and the evaluator's tests for that algorithm run (in one process, image-free)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.common.weights import export_weights
from agents.registry import algorithm
from hddpg.config import load_toml
from hddpg.metrics import LOSS, Q
from protocol.codec import decode, encode
from protocol.messages import ExperienceBatch
from protocol.recorder import ExperienceRecorder
from services.config import experiment_from_mapping
from services.evaluator.testing import (
    Evaluated,
    basic_result,
    basic_test,
    compound_result,
    compound_test,
    episode_seeds,
)
from services.learner.core import LearnerCore
from services.sim import make_env
from services.sim.env import EVENTS
from services.sim.units import thesis_to_env

SMALL = {
    "hddpg": {"meta_hidden": [16], "basic_critic_hidden": [16, 16], "actor_hidden": [16]},
    "multi_ddpg": {"critic_hidden": [16, 16], "actor_hidden": [16]},
    "ddpg": {"critic_hidden": [16, 16], "actor_hidden": [16]},
    "td3": {"critic_hidden": [16, 16], "actor_hidden": [16]},
    "dqn": {"hidden": [16]},
}


@pytest.mark.parametrize(
    ("config", "settings"),
    [
        ("hddpg_approach_target", {}),
        ("hddpg_approach_target", {"meta_n_step": 3}),  # replay chains the meta rewards
        ("multi_ddpg_basic3", {}),
        ("dqn_doorway_escape", {}),
        ("ddpg_approach_object", {}),
        ("td3_approach_object", {}),
    ],
    ids=["hddpg", "hddpg-n-step", "multi_ddpg", "dqn", "ddpg", "td3"],
)
def test_experience_from_a_real_simulator_trains_and_tests_the_algorithm(config, settings):
    data = load_toml(f"configs/{config}.toml")
    name = data["agent"]["algorithm"]
    data["agent"].update(SMALL[name], batch_size=8, learning_starts=8, replay_capacity=1000)
    data["agent"].update(settings)
    data["env"].update(image=False, max_steps=12)
    data.setdefault("learner", {}).update(replay_capacity=1000)
    exp = experiment_from_mapping(data)
    policy = algorithm(name).make_policy(exp.agent.config, exp.spec.obs_spec)
    core = LearnerCore(exp, device="cpu")
    assert core.replay.n_step == settings.get("meta_n_step", 1)
    env = make_env(exp.env.scenario, exp.env.config)
    rec = ExperienceRecorder("s0", frame_stack=0)
    obs, _ = env.reset(seed=1)
    policy.begin_episode()
    rec.begin_episode(obs)
    for _ in range(60):
        d = policy.act(obs, explore=True)
        obs, _, terminated, truncated, info = env.step(thesis_to_env(d.action))
        rec.record(obs, action=d.action, actor=d.actor, rewards=info["rewards"],
                   meta_reward=info["meta_reward"], terminated=terminated,
                   truncated=truncated, event=info["event"])  # fmt: skip
        if terminated or truncated:
            obs, _ = env.reset()
            policy.begin_episode()
            rec.begin_episode(obs)
        if rec.pending >= 8:
            core.ingest(decode(ExperienceBatch, encode(rec.take())))
    updates = 0
    while core.may_update():
        losses = core.update()
        updates += 1
    # U updates per inserted transition past the minimum (DQN: one per 4 steps)
    assert updates == math.floor(exp.updates_per_insert * (core.rate.inserts - exp.min_replay))
    assert updates > 10 and all(np.isfinite(v) for v in losses.values())
    # each figure declared a loss or a Q mean by the learner itself: the Q means it has
    # always published under q. (q_mean, q_mean_<g>, meta_q_mean), the rest under loss.
    declared = {name: losses.family(name) for name in losses}
    assert {n for n, f in declared.items() if f is Q} == {n for n in losses if "q_mean" in n}
    assert {n for n, f in declared.items() if f is LOSS} == {n for n in losses if "loss" in n}
    version, count, arrays = core.next_weights()
    policy.load_weights(arrays)
    loaded = export_weights(policy.network)  # the test below drives the learner's weights
    assert loaded.keys() == arrays.keys()
    assert all(np.array_equal(loaded[k], arrays[k]) for k in arrays)
    sigma, epsilon = core.exploration()
    policy.set_exploration(sigma=sigma or None, epsilon=epsilon)
    seeds = episode_seeds(0, 0, 2)
    done = Evaluated(version, count, core.episodes, exp.env.scenario, "0")
    assert exp.test_basic or exp.test_compound
    if exp.test_basic:
        tasks = [exp.spec.task_names.index(t) for t in exp.basic_tasks()]
        result = basic_result(basic_test(env, policy, tasks, seeds), exp.basic_tasks(), done)
        assert len(result.actor_reward_per_action) == exp.n_actors
        core.learner.set_test_performance(result.actor_reward_per_action)
    if exp.test_compound:
        episodes = compound_test(env, policy, seeds)
        result = compound_result(episodes, done)
        # every test episode is one the env ended (an event), within its 12 steps
        assert len(episodes) == result.episodes == 2
        assert all(e.event in EVENTS for e in episodes), [e.event for e in episodes]
        assert all(e.steps == 12 for e in episodes if e.event == "time_limit")
        assert all(1 <= e.steps <= 12 for e in episodes)
        assert result.success_rate == sum(e.success for e in episodes) / 2
        assert result.steps_mean == sum(e.steps for e in episodes) / 2
        assert result.reward_mean == pytest.approx(sum(e.reward for e in episodes) / 2)
        result.check()
    env.close()
