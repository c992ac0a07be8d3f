"""The basic tasks: each rewards exactly the motions it names (§3.6, §3.7, §4.5, §4.6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenarios import tasks
from scenarios.tasks import TASK_SETS, TASKS, Motion, measure_motion, reward_vector
from services.sim import make_env
from services.sim.robot import Pose2D

STEPS = 8
RNG = np.random.default_rng(0)


def _rewards_of(names, info) -> np.ndarray:
    return reward_vector(names, Motion(info["speed"], info["yaw_rate"]), RNG)


@pytest.fixture(scope="module")
def ideal_runs(basic12_env):
    """Each task's ideal fixed action driven for 8 steps from the arena centre: infos."""
    from services.sim.units import thesis_to_env

    runs = {}
    for name, task in TASKS.items():
        basic12_env.reset(options={"pose": (0.0, 0.0, 0.0)})
        infos = []
        for _ in range(STEPS):
            _, _, terminated, truncated, info = basic12_env.step(thesis_to_env(task.ideal_action))
            assert not (terminated or truncated), (name, info["event"])
            infos.append(info)
        runs[name] = infos
    return runs


@pytest.mark.parametrize("name", TASK_SETS["basic12"])
def test_each_of_the_12_tasks_is_rewarded_by_exactly_its_own_motion(basic12_env, ideal_runs, name):
    own = TASK_SETS["basic12"].index(name)
    vectors = np.array([info["rewards"] for info in ideal_runs[name]])  # the env's own vector
    assert vectors[:, own].sum() >= STEPS - 1  # the first step includes getting up to speed
    others = np.delete(vectors, own, axis=1)
    assert others.sum() == 0


@pytest.mark.parametrize("task_set", ["basic3", "basic6", "skills4", "skills4_58"])
def test_the_smaller_sets_reward_exactly_their_own_motions(ideal_runs, task_set):
    names = TASK_SETS[task_set]
    for own, name in enumerate(names):
        vectors = np.array([_rewards_of(names, info) for info in ideal_runs[name]])
        assert vectors[:, own].sum() >= STEPS - 1, name
        assert np.delete(vectors, own, axis=1).sum() == 0, name


def test_the_dqn_skill_actions_are_the_thesis_fixed_actions():
    assert tasks.SKILL_ACTIONS == {
        "forward": (1.18, 1.18),
        "backward": (-1.18, -1.18),
        "left": (-0.29, 0.89),
        "right": (0.89, -0.29),
    }


@pytest.mark.parametrize(
    ("speed", "yaw", "achieved"),
    [
        (0.30, 0.0, {"forward_fast"}),
        (0.20, 0.0, set()),  # between slow (< 0.18) and fast (> 0.22): neither
        (0.10, 2.0, {"forward_slow"}),
        (-0.25, -1.0, {"backward_fast"}),
        (-0.12, 0.0, {"backward_slow"}),
        (0.15, 12.0, {"forward_left_slow"}),
        (0.15, 30.0, {"forward_left_fast"}),
        (0.15, -12.0, {"forward_right_slow"}),
        (0.15, -30.0, {"forward_right_fast"}),
        (-0.15, -12.0, {"reverse_left_slow"}),
        (-0.15, -30.0, {"reverse_left_fast"}),
        (-0.15, 12.0, {"reverse_right_slow"}),
        (-0.15, 30.0, {"reverse_right_fast"}),
        (0.02, 40.0, set()),  # turning on the spot is none of the 12
        (0.0, 0.0, set()),
    ],
)
def test_12_task_thresholds_are_the_thesis_ones(speed, yaw, achieved):
    names = TASK_SETS["basic12"]
    got = reward_vector(names, Motion(speed, yaw), RNG)
    assert {n for n, r in zip(names, got, strict=True) if r == 1.0} == achieved


@pytest.mark.parametrize(
    ("speed", "yaw", "rewarded"),
    [
        (0.26, 0.0, "forward_58"),  # [1.18, 1.18], §5.8
        (-0.26, 0.0, "backward_58"),
        (0.064, 26.9, "left_58"),  # [-0.29, 0.89] as the calibrated robot drives it
        (0.063, -26.6, "right_58"),
        (1.10, 0.1, None),  # [5, 5]: the saturated forward skill earns nothing
        (0.036, 245.0, None),  # [-5, 5]: nor does the saturated turn
        (0.10, 0.0, None),  # too slow to count as the skill
        (0.30, 30.0, None),  # an arc is neither
    ],
)
def test_the_58_skills_reward_the_speeds_of_section_5_8_only(speed, yaw, rewarded):
    names = TASK_SETS["skills4_58"]
    got = reward_vector(names, Motion(speed, yaw), RNG)
    assert [n for n, r in zip(names, got, strict=True) if r == 1.0] == (
        [rewarded] if rewarded else []
    )


def test_turning_on_the_spot_is_a_left_or_right_skill_not_forward():
    names = TASK_SETS["skills4"]
    assert reward_vector(names, Motion(0.02, 40.0), RNG).tolist() == [0, 0, 1, 0]
    assert reward_vector(names, Motion(0.02, -40.0), RNG).tolist() == [0, 0, 0, 1]
    assert reward_vector(names, Motion(0.26, 0.5), RNG).tolist() == [1, 0, 0, 0]


def test_measure_motion_reads_speed_along_the_heading_and_wrapped_yaw_rate():
    before = Pose2D(1.0, 1.0, math.radians(170))
    after = Pose2D(1.0 - 0.13, 1.0, math.radians(-170))  # crossed +-180°
    m = measure_motion(before, after, 0.5)
    assert m.yaw_rate_dps == pytest.approx(40.0)
    assert m.speed_mps == pytest.approx(0.26, abs=1e-9)
    back = measure_motion(before, Pose2D(1.0 + 0.13, 1.0, math.radians(170)), 0.5)
    assert back.speed_mps == pytest.approx(-0.26 * math.cos(math.radians(10)))


def test_the_scalar_reward_is_the_selected_tasks(drive):
    env = make_env("Basic6", image=False, task="backward")
    try:
        env.reset(options={"pose": (0.0, 0.0, 0.0)})
        infos = drive(env, (-1.18, -1.18), 5)
    finally:
        env.close()
    assert env.unwrapped.task_index == 1
    assert [i["reward"] for i in infos] == [i["rewards"][1] for i in infos]
    assert sum(i["reward"] for i in infos) >= 4


def test_the_incompetent_actor_gets_seeded_random_0_1_rewards(drive):
    env = make_env("Basic6", image=False, incompetent_actor=True)
    try:
        assert env.unwrapped.task_names[-1] == "incompetent"
        assert len(env.unwrapped.task_names) == 7

        def episode():
            env.reset(seed=3, options={"pose": (0.0, 0.0, 0.0)})
            return [i["rewards"][-1] for i in drive(env, (0.0, 0.0), 40)]

        first, second = episode(), episode()
    finally:
        env.close()
    assert set(first) == {0.0, 1.0}
    assert 8 < sum(first) < 32
    assert first == second
