"""Every way an episode ends, each triggered by a scripted drive or a physical push."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

from services.sim import make_env
from services.sim.env import ActionError
from services.sim.robot import BODY_LENGTH_M, WHEEL_RADIUS_M
from services.sim.world import BASIC_HALF_SIZE_M


@pytest.fixture(scope="module")
def basic3():
    env = make_env("Basic3", image=False)
    yield env
    env.close()


@pytest.fixture(scope="module")
def approach():
    env = make_env("ApproachObject", image=False)
    yield env
    env.close()


def test_driving_into_a_wall_crashes_with_the_punishment_in_every_reward(basic3, drive):
    basic3.reset(options={"pose": (BASIC_HALF_SIZE_M - 1.0, 0.0, 0.0)})  # 0.75 m from the east wall
    infos = drive(basic3, (1.18, 1.18), 20)
    last = infos[-1]
    assert last["event"] == "crash"
    assert last["contact"] == "wall"
    assert last["terminated"] and not last["truncated"]
    assert last["reward"] == basic3.config.punishment == -0.5
    assert np.all(last["rewards"] == -0.5)
    assert all(i["event"] is None for i in infos[:-1])
    assert 4 <= len(infos) <= 8  # ~0.62 m at 0.13 m per step


def test_contact_is_checked_every_substep_so_a_fast_robot_stops_at_the_wall(basic3, drive):
    # full speed: 1.1 m/s, 0.55 m per step; it must not be found deep inside the wall
    basic3.reset(options={"pose": (BASIC_HALF_SIZE_M - 1.6, 0.0, 0.0)})
    last = drive(basic3, (5.0, 5.0), 20)[-1]
    assert last["event"] == "crash"
    front_m = basic3.unwrapped.ground_truth().pose.x_m + BODY_LENGTH_M / 2
    assert front_m == pytest.approx(BASIC_HALF_SIZE_M, abs=0.03)


def test_crash_in_a_compound_scenario_punishes_the_meta_critic_only(approach, drive):
    approach.reset(options={"pose": (1.3, 1.0, np.pi / 2)})  # facing the north wall
    last = drive(approach, (1.18, 1.18), 20)[-1]
    assert last["event"] == "crash"
    assert last["reward"] == last["meta_reward"] == approach.config.meta_punishment == -5.0
    assert set(last["rewards"].tolist()) <= {0.0, 1.0}  # basic critic not punished
    assert last["rewards"][approach.task_names.index("forward_58")] == 1.0


def _shove_sideways(env, roll_rate_rad_s: float = 8.0) -> None:
    """Roll the robot about its right wheels' outer edge, as a hard sideways shove does."""
    arm_z, arm_y = 0.14 - 0.0, 0.195 + 0.0475  # COM height, COM to the outer wheel edge
    w = roll_rate_rad_s
    p.resetBaseVelocity(
        env.unwrapped.robot_body,
        (0.0, -arm_z * w, arm_y * w),
        (w, 0.0, 0.0),
        physicsClientId=env.unwrapped.physics_client,
    )


def test_tipping_over_terminates_with_the_punishment(basic3, drive):
    basic3.reset(options={"pose": (0.0, 0.0, 0.0)})
    _shove_sideways(basic3)
    last = drive(basic3, (0.0, 0.0), 5)[-1]
    assert last["event"] == "tipped"
    assert last["terminated"]
    assert basic3.unwrapped.ground_truth().pose.tilt_deg > 45.0
    assert np.all(last["rewards"] == basic3.config.punishment)


def test_tipping_in_a_compound_scenario_punishes_the_basic_critic_only(approach, drive):
    approach.reset(options={"pose": (1.2, 1.0, 0.0)})  # it rolls towards -y: open floor
    _shove_sideways(approach)
    last = drive(approach, (0.0, 0.0), 5)[-1]
    assert last["event"] == "tipped"
    assert np.all(last["rewards"] == approach.config.punishment)
    assert last["reward"] == last["meta_reward"] == approach.config.meta_step_penalty


def test_a_gentle_shove_does_not_count_as_tipping(basic3, drive):
    basic3.reset(options={"pose": (0.0, 0.0, 0.0)})
    _shove_sideways(basic3, roll_rate_rad_s=3.0)
    infos = drive(basic3, (0.0, 0.0), 4)
    assert [i["event"] for i in infos] == [None] * 4


def test_commanding_motion_while_held_fast_truncates_as_stuck_without_punishment(basic3, drive):
    # Any touch of a wall or corner is already a crash here, so "stuck" (§5.5) is
    # exercised by holding the robot where it stands while its wheels spin.
    basic3.reset(options={"pose": (0.5, 0.5, 0.0)})
    c, body = basic3.unwrapped.physics_client, basic3.unwrapped.robot_body
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=c)
    hold = p.createConstraint(
        body, -1, -1, -1, p.JOINT_FIXED, (0, 0, 0), (0, 0, 0), pos, childFrameOrientation=orn,
        physicsClientId=c,
    )  # fmt: skip
    try:
        infos = drive(basic3, (1.18, 1.18), 20)
    finally:
        p.removeConstraint(hold, physicsClientId=c)
    last = infos[-1]
    assert last["event"] == "stuck"
    assert last["truncated"] and not last["terminated"]
    assert len(infos) == basic3.config.stuck_steps == 6
    assert all(i["reward"] == 0.0 for i in infos)
    assert all(abs(i["speed"]) < 0.01 for i in infos)


def test_standing_still_is_not_stuck(basic3, drive):
    basic3.reset(options={"pose": (0.0, 0.0, 0.0)})
    infos = drive(basic3, (0.0, 0.0), 10)
    assert [i["event"] for i in infos] == [None] * 10


def test_the_step_limit_truncates_with_time_limit(drive):
    env = make_env("Basic3", image=False, max_steps=3)
    try:
        env.reset(options={"pose": (0.0, 0.0, 0.0)})
        infos = drive(env, (0.5, 0.5), 10)
    finally:
        env.close()
    assert [i["event"] for i in infos] == [None, None, "time_limit"]
    assert infos[-1]["truncated"] and not infos[-1]["terminated"]


def test_stepping_a_finished_episode_needs_a_reset(basic3, drive):
    basic3.reset(options={"pose": (BASIC_HALF_SIZE_M - 1.0, 0.0, 0.0)})
    assert drive(basic3, (5.0, 5.0), 20)[-1]["event"] == "crash"
    with pytest.raises(gym.error.ResetNeeded):
        basic3.step(np.zeros(2, dtype=np.float32))


@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.1, 0.2, 0.3], [np.inf, 1.0]])
def test_an_action_that_is_not_two_finite_numbers_is_refused(basic3, action):
    basic3.reset(options={"pose": (0.0, 0.0, 0.0)})
    with pytest.raises(ActionError, match="action"):
        basic3.step(np.array(action, dtype=np.float32))


def test_wheel_radius_constant_matches_the_spec():
    assert WHEEL_RADIUS_M == 0.111
