"""The 10-episode tests: exactly N noise-free episodes from seeded random poses, scored as
the thesis scores them (reward per action of each actor on its task; compound success
rate, mean reward ± std, mean steps), and the learning-curve picture."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.common.acting import Decision
from protocol.codec import encode
from scenarios.tasks import SKILL_ACTIONS
from services.evaluator.plots import plot_learning_curves, read_eval_log
from services.evaluator.service import next_target
from services.evaluator.testing import (
    Episode,
    Evaluated,
    basic_result,
    basic_test,
    compound_result,
    compound_test,
    episode_seeds,
)
from services.sim import EnvConfig, make_env
from services.sim.scripted import ScriptedController

EVALUATED = Evaluated(7, 300, 40, "ApproachObject", "0")


class IdealSkills:
    """Actor g always does skill g's ideal action (forward, backward, left, right)."""

    def begin_episode(self) -> None:
        pass

    def act(self, obs, *, explore, actor=None):
        g = 0 if actor is None else actor
        return Decision(np.asarray(list(SKILL_ACTIONS.values())[g], np.float32), g)


class Scripted:
    """The ground-truth controller behind the policy interface (a near-perfect agent)."""

    def __init__(self, env) -> None:
        self.env, self.ctrl = env, ScriptedController("ApproachObject")

    def begin_episode(self) -> None:
        self.ctrl.begin_episode()

    def act(self, obs, *, explore, actor=None):
        return Decision(self.ctrl.act(self.env.unwrapped.ground_truth()), 0)


@pytest.fixture(scope="module")
def env():
    e = make_env("ApproachObject", EnvConfig(image=False, max_steps=30))  # scripted: ≤ 25
    yield e
    e.close()


def test_basic_test_scores_each_actor_on_its_own_task(env):
    seeds = episode_seeds(0, 40, 10)
    per_actor = basic_test(env, IdealSkills(), [0, 1], seeds)  # forward, backward
    assert [len(eps) for eps in per_actor] == [10, 10]
    result = basic_result(per_actor, ("forward", "backward"), EVALUATED)
    assert result.kind == "basic" and result.episodes == 10
    # each skill's ideal action earns its task on every step but the first few
    assert all(p > 0.6 for p in result.actor_reward_per_action)
    assert result.details["forward.reward_per_action"] == result.actor_reward_per_action[0]
    assert (result.weights_version, result.update_count, result.global_episode) == (7, 300, 40)
    result.check()


def test_a_skill_scored_on_another_task_earns_nothing(env):
    per_actor = basic_test(env, IdealSkills(), [1], episode_seeds(0, 0, 10))  # forward, backward
    assert basic_result(per_actor, ("backward",), EVALUATED).actor_reward_per_action == (0.0,)


def test_compound_test_counts_successes_rewards_and_steps(env):
    episodes = compound_test(env, Scripted(env), episode_seeds(0, 40, 10))
    result = compound_result(episodes, EVALUATED)
    assert result.episodes == 10 and result.success_rate == 1.0
    # meta reward: 10 on success, -0.01 on every other step
    assert result.reward_mean == pytest.approx(10 - 0.01 * (result.steps_mean - 1), abs=1e-6)
    assert result.reward_std < 0.1 and 5 <= result.steps_mean <= 30
    standing = compound_result(
        compound_test(env, IdealSkills(), episode_seeds(0, 40, 10)), EVALUATED
    )
    assert standing.success_rate < 1.0


def test_tests_are_reproducible_from_the_run_seed_and_the_global_episode(env):
    a = compound_test(env, IdealSkills(), episode_seeds(3, 100, 4))
    b = compound_test(env, IdealSkills(), episode_seeds(3, 100, 4))
    assert a == b
    assert episode_seeds(3, 100, 10) != episode_seeds(3, 200, 10) != episode_seeds(4, 100, 10)
    assert len(set(episode_seeds(3, 100, 10))) == 10


def test_next_test_follows_the_log_and_skips_nothing_it_has_not_done():
    assert next_target([], every=100, at_start=True) == 0
    assert next_target([], every=100, at_start=False) == 100
    assert next_target([{"global_episode": 0}], every=100, at_start=True) == 100
    assert next_target([{"global_episode": 230}], every=100, at_start=True) == 300


def test_learning_curves_are_drawn_from_the_eval_log(tmp_path):
    log = tmp_path / "eval.jsonl"
    lines = []
    for i, ep in enumerate((0, 100, 200)):
        done = Evaluated(i + 1, 10 * i, ep, "ApproachObject", "0")
        eps = [
            Episode(reward=-0.1 + i, steps=10, event="time_limit", task_reward=i) for _ in range(10)
        ]
        lines.append(encode(basic_result([eps, eps], ("forward", "left"), done)))
        lines.append(encode(compound_result(eps, done)))
    log.write_bytes(b"\n".join(lines) + b"\nnot json\n")
    results = read_eval_log(log)
    assert [r["global_episode"] for r in results] == [0, 0, 100, 100, 200, 200]
    out = plot_learning_curves(results, tmp_path / "plots" / "curves.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    assert plot_learning_curves([], tmp_path / "none.png") is None
    assert json.loads(lines[2])["actor_reward_per_action"] == [0.1, 0.1]
