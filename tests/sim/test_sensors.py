"""What the robot senses: camera content (by pixel statistics), ranges, wheel speeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.sim import make_env
from services.sim.world import FLOOR_GREY, SKY_GREY

BRIGHT = 200  # only the white target is this bright (walls <= ~178, sky ~128)
DARK = 20  # only the black decoy is this dark (door sides >= ~31, floor ~77)
CENTRE = slice(22, 42)


@pytest.fixture(scope="module")
def target_env():
    env = make_env("ApproachTarget", frame_stack=1)
    yield env
    env.close()


def _frame(env, pose):
    obs, _ = env.reset(options={"pose": pose})
    return obs["image"][-1]


def _outside_centre(frame: np.ndarray) -> np.ndarray:
    return np.concatenate([frame[:, : CENTRE.start], frame[:, CENTRE.stop :]], axis=1)


def test_camera_shows_the_target_when_the_robot_faces_it(target_env):
    facing = _frame(target_env, (-0.9, -1.5, math.pi / 2))  # target 1.5 m ahead
    bright = facing >= BRIGHT
    assert bright[:, CENTRE].sum() > 150  # a white blob straight ahead
    assert _outside_centre(bright).sum() == 0
    rows = np.flatnonzero(bright.any(axis=1))
    assert rows.min() < 32 < rows.max()  # it stands across the horizon
    away = _frame(target_env, (-0.9, -1.5, -math.pi / 2))
    assert (away >= BRIGHT).sum() == 0


def test_camera_tells_the_decoy_from_the_target_by_brightness(target_env):
    decoy = _frame(target_env, (0.9, -1.5, math.pi / 2))  # decoy 1.5 m ahead
    target = _frame(target_env, (-0.9, -1.5, math.pi / 2))
    assert (decoy[:, CENTRE] <= DARK).sum() > 150 and (decoy >= BRIGHT).sum() == 0
    assert (target[:, CENTRE] >= BRIGHT).sum() > 150 and (target <= DARK).sum() == 0
    assert target[:, CENTRE].mean() - decoy[:, CENTRE].mean() > 50


def test_camera_paints_floor_below_and_sky_above_the_horizon():
    env = make_env("Basic3", frame_stack=1)
    try:
        frame = _frame(env, (-2.0, 0.0, 0.0))  # a far wall 5 m ahead
    finally:
        env.close()
    assert np.all(frame[-1] == round(FLOOR_GREY * 255))
    assert np.all(frame[0] == round(SKY_GREY * 255))
    assert frame.dtype == np.uint8 and frame.shape == (64, 64)


@pytest.fixture(scope="module")
def basic_env():
    env = make_env("Basic3", image=False)
    yield env
    env.close()


@pytest.mark.parametrize(
    ("pose", "expected"),
    [
        ((0.5, -1.0, 0.0), [7.0, 5.0, 5.5, 6.5]),  # [left (+y), right, front (+x), back]
        ((0.5, -1.0, math.pi / 2), [6.5, 5.5, 7.0, 5.0]),
        ((-2.0, 2.5, math.pi), [8.5, 3.5, 4.0, 8.0]),  # facing west: left is south
    ],
)
def test_ranges_are_left_right_front_back_metres_to_the_walls(basic_env, pose, expected):
    obs, _ = basic_env.reset(options={"pose": pose})
    assert obs["sensors"][:4] == pytest.approx(expected, abs=0.01)


def test_ranges_read_the_10_m_maximum_through_the_doorways():
    env = make_env("DoorwayEscape", image=False)
    try:
        obs, _ = env.reset(options={"pose": (0.0, 0.0, 0.0)})  # every ray leaves by a door
        assert obs["sensors"][:4].tolist() == [10.0] * 4
        obs, _ = env.reset(options={"pose": (0.0, 1.0, 0.0)})  # on the north-south axis
        assert obs["sensors"][:4] == pytest.approx([10.0, 10.0, 2.0, 2.0], abs=0.01)
    finally:
        env.close()


def test_wheel_sensors_report_measured_side_speeds_in_thesis_units(basic_env, drive):
    basic_env.reset(options={"pose": (-1.0, 0.0, 0.0)})
    drive(basic_env, (-0.29, 0.89), 3)
    obs, *_ = basic_env.step(np.array([-0.29, 0.89], dtype=np.float32) / 5)
    assert obs["sensors"][4:] == pytest.approx([-0.29, 0.89], abs=0.05)
    obs, _ = basic_env.reset(options={"pose": (-1.0, 0.0, 0.0)})
    assert obs["sensors"][4:].tolist() == [0.0, 0.0]
