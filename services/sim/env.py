"""The Gymnasium environments: a base env with template hooks, and the basic-task envs.

``P3ATEnv`` owns the robot in a layout, the sensors and the episode bookkeeping; what a
scenario changes is in hooks, in the style of gym-pybullet-drones: ``_make_layout``,
``_start_ok``, ``_is_success``, ``_compute_obs``,
``_compute_reward_vector``, ``_compute_reward``, ``_compute_meta_reward``,
``_compute_terminated``, ``_compute_truncated``, ``_compute_info``. The basic-task envs
are below; the compound scenarios are in scenarios.py.

One step: the action (Box(-1, 1, (2,)), x5 = thesis units [left, right]) sets the
wheel speed targets, the physics runs one control period (0.5 s = 120 substeps of
1/240 s) checking for contact with anything but the floor after every substep (a contact
ends the step early: crash), then the sensors are read. The motion over the step (speed,
yaw rate) is what the task rewards judge and what ``info`` reports.

Events (``info["event"]``), first match wins: "crash" (touched a wall, door side, target
or decoy), "tipped" (base tilted more than 45°, §3.5), "success" (compound scenarios),
"stuck" (``stuck_steps`` consecutive steps commanding at least 0.25 thesis units on a
side while moving less than 1 cm and turning less than 1°, §5.5), "time_limit" (the
``max_steps``-th step), else None. crash/tipped/success terminate; stuck/time_limit
truncate (bootstrap through them).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hddpg.config import from_mapping, to_mapping
from hddpg.errors import ConfigError, HddpgError
from scenarios import tasks
from scenarios.catalogue import env_spec
from scenarios.config import EnvConfig
from services.sim import physics
from services.sim.robot import Pose2D, pose_from
from services.sim.sensors import IMAGE_SIZE, RANGE_MAX_M, Camera, RangeSensor, top_down
from services.sim.units import THESIS_ACTION_MAX, env_to_thesis
from services.sim.world import GroundTruth, Layout, World, basic_layout, random_start

TIP_DEG = 45.0
STUCK_COMMAND_UNITS = 0.25
STUCK_MOVE_M = 0.01
STUCK_TURN_DEG = 1.0

EVENTS = ("crash", "tipped", "success", "stuck", "time_limit")
TERMINAL_EVENTS = frozenset({"crash", "tipped", "success"})
TRUNCATING_EVENTS = frozenset({"stuck", "time_limit"})

SENSOR_LOW = np.array([0, 0, 0, 0, -THESIS_ACTION_MAX, -THESIS_ACTION_MAX], dtype=np.float32)
SENSOR_HIGH = np.array([RANGE_MAX_M] * 4 + [THESIS_ACTION_MAX, THESIS_ACTION_MAX], dtype=np.float32)
SENSOR_NAMES = (
    "range_left_m",
    "range_right_m",
    "range_front_m",
    "range_back_m",
    "wheel_left",
    "wheel_right",
)


class ActionError(HddpgError, ValueError):
    """An action that is not two finite numbers."""


def resolve_config(config: EnvConfig | None, options: Mapping[str, Any]) -> EnvConfig:
    """``config`` with ``options`` (keyword settings, as ``gymnasium.make`` passes them)
    laid over it; unknown keys and wrong types raise ConfigError."""
    base = to_mapping(config) if config is not None else {}
    return from_mapping(EnvConfig, {**base, **options}, where="env")


class P3ATEnv(gym.Env):
    """The simulated Pioneer 3AT in a walled arena (base class; see module docstring).

    Public beyond the Gymnasium API: ``config``, ``scenario``, ``task_names``,
    ``frame_stack``, ``max_steps``, ``layout``, ``ground_truth()``, ``physics_client`` and
    ``robot_body`` (pybullet ids, for tests that push the robot around).
    ``reset(options={"pose": (x_m, y_m, yaw_rad)})`` starts from a given pose instead of
    a random one.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": round(1 / physics.CONTROL_PERIOD_S),
    }
    scenario: ClassVar[str] = ""  # its entry in scenarios.catalogue: tasks, shapes, S_max

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **options: Any
    ) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.config = resolve_config(config, options)
        spec = env_spec(self.scenario, self.config)
        self.frame_stack = spec.frame_stack
        self.max_steps = spec.max_steps
        self.task_names: tuple[str, ...] = spec.task_names
        self.layout: Layout = self._make_layout()
        self._world = World(self.layout)
        self.physics_client = self._world.client
        self.robot_body = self._world.robot.body
        self._camera = Camera(self.physics_client) if self.config.image else None
        self._ranges = RangeSensor(self.physics_client)

        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        sensors = spaces.Box(SENSOR_LOW, SENSOR_HIGH, dtype=np.float32)
        if self.config.image:
            image = spaces.Box(0, 255, (self.frame_stack, IMAGE_SIZE, IMAGE_SIZE), dtype=np.uint8)
            self.observation_space = spaces.Dict({"image": image, "sensors": sensors})
        else:
            self.observation_space = spaces.Dict({"sensors": sensors})

        self._frames = np.zeros((self.frame_stack, IMAGE_SIZE, IMAGE_SIZE), dtype=np.uint8)
        self._sensors = np.zeros(6, dtype=np.float32)
        self._pose = Pose2D(0.0, 0.0, 0.0)
        self._steps = 0
        self._stalled = 0
        self._needs_reset = True
        self._seeded = False

    # --- hooks ---------------------------------------------------------------------------
    def _make_layout(self) -> Layout:
        return basic_layout()

    def _start_ok(self, x_m: float, y_m: float, yaw_rad: float) -> bool:
        """Veto random starts beyond being free of obstacles (e.g. already succeeding)."""
        return True

    def _is_success(self, pose: Pose2D) -> bool:
        return False

    def _compute_obs(self) -> dict[str, np.ndarray]:
        obs = {"sensors": self._sensors.copy()}
        if self._camera is not None:
            obs = {"image": self._frames.copy(), **obs}
        return obs

    def _compute_reward_vector(self, motion: tasks.Motion, event: str | None) -> np.ndarray:
        raise NotImplementedError

    def _compute_meta_reward(self, event: str | None) -> float:
        return 0.0

    def _compute_reward(self, rewards: np.ndarray, meta_reward: float) -> float:
        raise NotImplementedError

    def _compute_terminated(self, event: str | None) -> bool:
        return event in TERMINAL_EVENTS

    def _compute_truncated(self, event: str | None) -> bool:
        return event in TRUNCATING_EVENTS

    def _compute_info(
        self,
        event: str | None,
        motion: tasks.Motion,
        rewards: np.ndarray,
        meta_reward: float,
        contact: str | None,
    ) -> dict[str, Any]:
        return {
            "event": event,
            "speed": motion.speed_mps,
            "yaw_rate": motion.yaw_rate_dps,
            "rewards": rewards,
            "meta_reward": meta_reward,
            "contact": contact,
            "steps": self._steps,
            "pose": np.array([self._pose.x_m, self._pose.y_m, self._pose.yaw_rad]),
        }

    # --- Gymnasium API -------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is None and not self._seeded:
            seed = self.config.seed
        if seed is not None:
            self._seeded = True
        super().reset(seed=seed)
        options = options or {}
        if "pose" in options:
            x, y, yaw = (float(v) for v in options["pose"])
        else:
            x, y, yaw = random_start(self.layout, self.np_random, self._start_ok)
        self._world.reset_robot(x, y, yaw)
        self._steps = 0
        self._stalled = 0
        self._needs_reset = False
        self._read_sensors(first=True)
        return self._compute_obs(), {
            "pose": np.array([self._pose.x_m, self._pose.y_m, self._pose.yaw_rad])
        }

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step() (and after an episode ends)")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ActionError(f"action: expected 2 finite numbers, got {a.tolist()!r}")
        thesis = env_to_thesis(np.clip(a, -1.0, 1.0))
        self._world.robot.command(thesis)
        before = self._pose
        substeps, piece = self._world.advance(physics.SUBSTEPS_PER_STEP)
        self._read_sensors()
        motion = tasks.measure_motion(before, self._pose, substeps * physics.TIME_STEP_S)
        self._steps += 1
        event = self._compute_event(piece is not None, before, thesis)
        rewards = self._compute_reward_vector(motion, event)
        meta_reward = self._compute_meta_reward(event)
        reward = self._compute_reward(rewards, meta_reward)
        terminated = self._compute_terminated(event)
        truncated = self._compute_truncated(event)
        self._needs_reset = terminated or truncated
        info = self._compute_info(event, motion, rewards, meta_reward, piece and piece.kind)
        return self._compute_obs(), float(reward), terminated, truncated, info

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Top-down RGB view (uint8 320 x 320 x 3) of the arena and robot when the env
        was made with render_mode "rgb_array", or when asked with mode="rgb_array"."""
        if mode not in (None, "rgb_array"):
            raise ConfigError(f"render mode: expected 'rgb_array', got {mode!r}")
        if (mode or self.render_mode) != "rgb_array":
            return None
        return top_down(self.physics_client, self.layout)

    def close(self) -> None:
        self._world.close()

    # --- public helpers ------------------------------------------------------------------
    def ground_truth(self) -> GroundTruth:
        """The true robot pose and the layout: for scripted controllers and pictures."""
        return GroundTruth(self._pose, self.layout, self._steps)

    # --- internals -----------------------------------------------------------------------
    def _read_sensors(self, first: bool = False) -> None:
        position, quaternion = self._world.robot.base_state()
        self._pose = pose_from(position, quaternion)
        ranges = self._ranges.read(position, quaternion)
        wheels = self._world.robot.wheel_speeds_thesis()
        self._sensors = np.clip(
            np.array([*ranges, *wheels], dtype=np.float32), SENSOR_LOW, SENSOR_HIGH
        )
        if self._camera is not None:
            frame = self._camera.frame(position, quaternion)
            if first:
                self._frames[:] = frame
            else:
                self._frames[:-1] = self._frames[1:]
                self._frames[-1] = frame

    def _compute_event(self, touched: bool, before: Pose2D, thesis: np.ndarray) -> str | None:
        after = self._pose
        commanded = float(np.max(np.abs(thesis))) >= STUCK_COMMAND_UNITS
        moved = np.hypot(after.x_m - before.x_m, after.y_m - before.y_m) >= STUCK_MOVE_M
        turn = np.degrees(np.angle(np.exp(1j * (after.yaw_rad - before.yaw_rad))))
        turned = abs(turn) >= STUCK_TURN_DEG
        self._stalled = self._stalled + 1 if commanded and not (moved or turned) else 0
        if touched:
            return "crash"
        if after.tilt_deg > TIP_DEG:
            return "tipped"
        if self._is_success(after):
            return "success"
        if self.config.stuck_steps and self._stalled >= self.config.stuck_steps:
            return "stuck"
        if self._steps >= self.max_steps:
            return "time_limit"
        return None


class BasicTasksEnv(P3ATEnv):
    """§3.6/§3.7/§4.5: an obstacle-free 12 x 12 m walled space and a set of basic tasks.

    The scalar reward is the selected task's (``config.task``, default the first);
    ``info["rewards"]`` scores the step on every task of the set; a crash or tip puts
    ``config.punishment`` in every element and ends the episode.
    """

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **options: Any
    ) -> None:
        super().__init__(config, render_mode, **options)
        task = self.config.task or self.task_names[0]
        if task not in self.task_names:
            self.close()
            raise ConfigError(f"task: expected one of {', '.join(self.task_names)}, got {task!r}")
        self.task = task
        self.task_index = self.task_names.index(task)

    def _compute_reward_vector(self, motion: tasks.Motion, event: str | None) -> np.ndarray:
        rewards = tasks.reward_vector(self.task_names, motion, self.np_random)
        if event in ("crash", "tipped"):
            rewards[:] = self.config.punishment
        return rewards

    def _compute_reward(self, rewards: np.ndarray, meta_reward: float) -> float:
        return float(rewards[self.task_index])


class Basic3Env(BasicTasksEnv):
    """§3.6: go straight, turn left, turn right."""

    scenario = "Basic3"


class Basic6Env(BasicTasksEnv):
    """§4.5: forward, backward, forward-left/right, reverse-left/right."""

    scenario = "Basic6"


class Basic12Env(BasicTasksEnv):
    """§3.7/§4.5: the twelve highly constrained tasks (0.18 / 0.22 m/s, 25 °/s)."""

    scenario = "Basic12"
