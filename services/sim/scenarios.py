"""The compound scenarios of §5.5, each a P3ATEnv that overrides only what differs.

1. ApproachObject: a 4 x 4 m walled space with one target (white cylinder) in the middle.
2. ApproachTarget: the target and a decoy (black box) 1.8 m apart; touching the decoy is
   a crash like touching a wall.
3. DoorwayEscape: a 4 x 4 m walled space with a 1.0 m doorway in the middle of each wall
   (the robot is 0.50 m wide); touching a door side is a crash.

Success, geometrically (checked at the end of every step):
- approach (1, 2): the target's centre is at most ``APPROACH_DISTANCE_M`` (0.75 m) from
  the robot's centre — the target's surface within 0.6 m, i.e. ~0.35 m in front of the
  bumper when facing it — and within +-``APPROACH_BEARING_DEG`` (30°) of the heading, so
  it is inside the camera's 60° field of view. Touching the target is a crash.
- escape (3): every corner of the robot's 0.51 x 0.50 m footprint is beyond the outer face
  of the same wall. The robot can only get there through a doorway (any other way
  touches a wall), so this is "fully passed the wall line through an opening".

Rewards (§5.3.1): the scalar reward is the meta reward: ``meta_reward`` (10) on success,
``meta_punishment`` (-5) on a crash, ``meta_step_penalty`` (-0.01) on every other step
(tipping and getting stuck are not the meta critic's fault, so they are not punished).
``info["rewards"]`` is the basic reward vector over h-DDPG's skills forward, backward,
left, right (+ "incompetent" if asked); it carries ``punishment`` only when tipped.
Random starts are free of obstacles and not already succeeding; for the approach
scenarios at least 1.0 m from the target's centre.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from hddpg.errors import ConfigError
from scenarios import tasks
from scenarios.config import EnvConfig
from services.sim.env import P3ATEnv
from services.sim.robot import Pose2D, footprint_corners_m
from services.sim.world import (
    Layout,
    Piece,
    approach_object_layout,
    approach_target_layout,
    doorway_escape_layout,
)

APPROACH_DISTANCE_M = 0.75
APPROACH_BEARING_DEG = 30.0
APPROACH_START_MIN_M = 1.0


def bearing_rad(pose: Pose2D, x_m: float, y_m: float) -> float:
    """Angle of a point relative to the robot's heading, wrapped to [-pi, pi]."""
    a = math.atan2(y_m - pose.y_m, x_m - pose.x_m) - pose.yaw_rad
    return math.atan2(math.sin(a), math.cos(a))


def approached(target: Piece, pose: Pose2D) -> bool:
    """Scenario 1/2 success: near the target and facing it (see module docstring)."""
    tx, ty = target.center_m
    near = math.hypot(tx - pose.x_m, ty - pose.y_m) <= APPROACH_DISTANCE_M
    return near and abs(math.degrees(bearing_rad(pose, tx, ty))) <= APPROACH_BEARING_DEG


def footprint_world_m(pose: Pose2D) -> np.ndarray:
    """The robot footprint's 4 corners in world (x, y), metres."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    corners = footprint_corners_m()
    return np.stack(
        [
            pose.x_m + c * corners[:, 0] - s * corners[:, 1],
            pose.y_m + s * corners[:, 0] + c * corners[:, 1],
        ],
        axis=1,
    )


def escaped(layout: Layout, pose: Pose2D) -> bool:
    """Scenario 3 success: the whole footprint beyond one wall's outer face."""
    out = layout.outer_half_size_m
    xy = footprint_world_m(pose)
    return bool(
        np.all(xy[:, 0] > out)
        or np.all(xy[:, 0] < -out)
        or np.all(xy[:, 1] > out)
        or np.all(xy[:, 1] < -out)
    )


class CompoundEnv(P3ATEnv):
    """Base of the three compound scenarios: meta reward, the four skills' reward vector."""

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **options: Any
    ) -> None:
        super().__init__(config, render_mode, **options)
        if self.config.task is not None:
            self.close()
            raise ConfigError(
                f"task: compound scenarios reward the meta task and take no task, "
                f"got {self.config.task!r}"
            )

    def _compute_reward_vector(self, motion: tasks.Motion, event: str | None) -> np.ndarray:
        rewards = tasks.reward_vector(self.task_names, motion, self.np_random)
        if event == "tipped":
            rewards[:] = self.config.punishment
        return rewards

    def _compute_meta_reward(self, event: str | None) -> float:
        if event == "success":
            return self.config.meta_reward
        if event == "crash":
            return self.config.meta_punishment
        return self.config.meta_step_penalty

    def _compute_reward(self, rewards: np.ndarray, meta_reward: float) -> float:
        return meta_reward


class ApproachObjectEnv(CompoundEnv):
    """§5.5 scenario 1: approach the single target."""

    scenario: ClassVar[str] = "ApproachObject"

    def _make_layout(self) -> Layout:
        return approach_object_layout()

    def _start_ok(self, x_m: float, y_m: float, yaw_rad: float) -> bool:
        tx, ty = self.layout.target.center_m
        return math.hypot(tx - x_m, ty - y_m) >= APPROACH_START_MIN_M

    def _is_success(self, pose: Pose2D) -> bool:
        return approached(self.layout.target, pose)


class ApproachTargetEnv(ApproachObjectEnv):
    """§5.5 scenario 2: approach the target, not the decoy (touching it is a crash)."""

    scenario: ClassVar[str] = "ApproachTarget"

    def _make_layout(self) -> Layout:
        return approach_target_layout()


class DoorwayEscapeEnv(CompoundEnv):
    """§5.5 scenario 3: leave through any of the four doorways without touching a side."""

    scenario: ClassVar[str] = "DoorwayEscape"

    def _make_layout(self) -> Layout:
        return doorway_escape_layout()

    def _is_success(self, pose: Pose2D) -> bool:
        return escaped(self.layout, pose)
