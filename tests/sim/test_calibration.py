"""Calibration against the thesis's measured robot (§5.8), in thesis action units.

Measured from the simulated base motion over 3 s of steady driving (after 1 s to get up
to speed): [1.18, 1.18] drives at ~0.2606 m/s, [-0.29, 0.89] turns left at ~27.69 °/s,
both mirrored; the robot neither drifts sideways nor tips while doing it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

WARMUP_STEPS = 2  # 1 s
MEASURE_STEPS = 6  # 3 s
PERIOD_S = 0.5


def steady_motion(env, drive, thesis_action, yaw0: float):
    env.reset(options={"pose": (0.0, 0.0, yaw0)})
    drive(env, thesis_action, WARMUP_STEPS)
    start = env.unwrapped.ground_truth().pose
    yaws, tilt = [start.yaw_rad], 0.0
    for info in drive(env, thesis_action, MEASURE_STEPS):
        assert info["event"] is None
        yaws.append(float(info["pose"][2]))
        tilt = max(tilt, env.unwrapped.ground_truth().pose.tilt_deg)
    end = env.unwrapped.ground_truth().pose
    seconds = MEASURE_STEPS * PERIOD_S
    dx, dy = end.x_m - start.x_m, end.y_m - start.y_m
    forward = (dx * math.cos(start.yaw_rad) + dy * math.sin(start.yaw_rad)) / seconds
    sideways = (-dx * math.sin(start.yaw_rad) + dy * math.cos(start.yaw_rad)) / seconds
    turned = np.unwrap(yaws)
    yaw_rate = math.degrees(turned[-1] - turned[0]) / seconds
    return forward, sideways, yaw_rate, tilt


@pytest.mark.parametrize("yaw0", [0.0, 2.3], ids=["facing_east", "facing_northwest"])
@pytest.mark.parametrize(
    ("action", "speed_mps"), [((1.18, 1.18), 0.26), ((-1.18, -1.18), -0.26)], ids=["fwd", "back"]
)
def test_straight_action_drives_at_thesis_speed_without_drift(
    basic12_env, drive, action, speed_mps, yaw0
):
    forward, sideways, yaw_rate, tilt = steady_motion(basic12_env, drive, action, yaw0)
    assert forward == pytest.approx(speed_mps, abs=0.02)
    assert abs(sideways) < 0.005
    assert abs(yaw_rate) < 0.5
    assert tilt < 5.0


@pytest.mark.parametrize("yaw0", [0.0, -1.2], ids=["facing_east", "facing_southeast"])
@pytest.mark.parametrize(
    ("action", "yaw_rate_dps"),
    [((-0.29, 0.89), 27.7), ((0.89, -0.29), -27.7)],
    ids=["left", "right"],
)
def test_turn_action_turns_at_thesis_rate_without_tipping(
    basic12_env, drive, action, yaw_rate_dps, yaw0
):
    forward, _, yaw_rate, tilt = steady_motion(basic12_env, drive, action, yaw0)
    assert yaw_rate == pytest.approx(yaw_rate_dps, abs=3.0)
    # the thesis's turn has a little forward speed ((0.89 - 0.29) / 2 units); an arc, not a skid
    assert 0.0 < forward < 0.1
    assert tilt < 5.0


def test_turns_are_mirror_images(basic12_env, drive):
    _, side_left, left, _ = steady_motion(basic12_env, drive, (-0.29, 0.89), 0.0)
    _, side_right, right, _ = steady_motion(basic12_env, drive, (0.89, -0.29), 0.0)
    assert left == pytest.approx(-right, abs=1.0)
    assert side_left == pytest.approx(-side_right, abs=0.01)
