"""The robot model: our own URDF from simple shapes with the Pioneer 3AT's dimensions."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from services.sim import robot
from services.sim.robot import URDF_PATH, pose_from, urdf_text
from services.sim.world import World, basic_layout


@pytest.fixture(scope="module")
def world():
    w = World(basic_layout())
    yield w
    w.close()


def test_checked_in_urdf_is_what_the_generator_writes():
    assert URDF_PATH.read_text() == urdf_text(), "regenerate with python -m services.sim.robot"


def test_urdf_uses_only_simple_shapes():
    text = urdf_text()
    assert "<mesh" not in text
    assert text.count("<cylinder") == 8  # 4 wheels: visual + collision
    assert text.count('type="continuous"') == 4


def test_robot_has_the_pioneer_3at_bounding_box(world):
    world.reset_robot(0.0, 0.0, 0.0)
    c, b = world.client, world.robot.body
    boxes = [p.getAABB(b, link, physicsClientId=c) for link in range(-1, 4)]
    lo = np.min([bx[0] for bx in boxes], axis=0)
    hi = np.max([bx[1] for bx in boxes], axis=0)
    size = hi - lo
    # AABBs carry bullet's collision margin of a few mm
    assert size[0] == pytest.approx(robot.BODY_LENGTH_M, abs=0.015)
    assert size[1] == pytest.approx(robot.BODY_WIDTH_M, abs=0.015)
    assert hi[2] == pytest.approx(robot.BODY_HEIGHT_M, abs=0.015)
    assert lo[2] == pytest.approx(0.0, abs=0.015)


def test_robot_mass_is_the_real_robots_12_kg(world):
    c, b = world.client, world.robot.body
    total = sum(p.getDynamicsInfo(b, link, physicsClientId=c)[0] for link in range(-1, 4))
    assert total == pytest.approx(12.0)


def test_wheels_sit_on_the_pioneer_track_and_wheelbase(world):
    c, b = world.client, world.robot.body
    world.reset_robot(0.0, 0.0, 0.0)
    centres = np.array([p.getLinkState(b, j, physicsClientId=c)[4] for j in range(4)])
    assert np.ptp(centres[:, 0]) == pytest.approx(robot.WHEELBASE_M, abs=1e-3)
    assert np.ptp(centres[:, 1]) == pytest.approx(robot.TRACK_M, abs=1e-3)
    assert centres[:, 2] == pytest.approx(robot.WHEEL_RADIUS_M, abs=0.01)


@pytest.mark.parametrize(("roll", "pitch", "yaw"), [(0, 0, 2.5), (0.3, -0.2, -1.0), (0, 1.2, 0.4)])
def test_pose_from_reads_heading_and_tilt_of_a_quaternion(roll, pitch, yaw):
    q = p.getQuaternionFromEuler((roll, pitch, yaw))
    pose = pose_from((1.0, 2.0, 0.1), q)
    rot = np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)
    assert pose.tilt_deg == pytest.approx(math.degrees(math.acos(rot[2, 2])), abs=1e-6)
    # heading: where the robot's x axis points, projected on the floor
    assert pose.yaw_rad == pytest.approx(math.atan2(rot[1, 0], rot[0, 0]), abs=1e-9)
