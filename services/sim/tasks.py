"""The basic tasks (§3.6, §3.7, §4.5, §5.5): named reward functions of one step's motion.

Every task is judged from the motion measured over the step — the signed forward speed
(m/s, + forward) and the yaw rate (°/s, + = turning left, counter-clockwise seen from
above) — and earns 1 when the step achieves it, else 0. In multi-DDPG and h-DDPG every
step is scored by *all* tasks of the set (the reward vector, §4.2 / §5.3.1), whichever
actor acted.

Thresholds. The 12-task set's are the thesis's (§3.7): fast is faster than 0.22 m/s,
slow slower than 0.18 m/s, a fast turn is faster than 25 °/s, a slow turn slower. Where
the thesis is silent we choose:
- ``MOVING_MPS`` = 0.05 m/s: slower than this the robot is not going anywhere;
- ``STRAIGHT_DPS`` = 5 °/s: a straight motion turns slower than this, a turn faster.
The calibrated robot drives straight at well under 1 °/s and its slowest useful turns
(the thesis's own [-0.29, 0.89] gives 27.7 °/s) are far above 5 °/s.

Naming of the curved motions: left/right name the side the path bends toward, seen
from the robot. Forward-left turns counter-clockwise; reverse-left moves backward while
its rear swings left, i.e. it turns *clockwise* (like a car reversing with the wheel
turned left). The incompetent actor's task (§4.6) is a random 0/1 with no meaning.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from services.sim.robot import Pose2D

MOVING_MPS = 0.05
STRAIGHT_DPS = 5.0
SLOW_MPS = 0.18
FAST_MPS = 0.22
FAST_TURN_DPS = 25.0

INCOMPETENT = "incompetent"


@dataclass(frozen=True)
class Motion:
    """What the robot did over one step."""

    speed_mps: float  # signed forward speed
    yaw_rate_dps: float  # + = counter-clockwise (left)


def measure_motion(before: Pose2D, after: Pose2D, duration_s: float) -> Motion:
    """Motion between two poses: displacement along the mean heading, and the heading
    change (wrapped to +-180°), both per second. Exact for the arcs a skid-steer robot
    drives within a step as long as it turns less than 180° per step (it turns at most
    ~120° in a 0.5 s step)."""
    dyaw = math.atan2(
        math.sin(after.yaw_rad - before.yaw_rad), math.cos(after.yaw_rad - before.yaw_rad)
    )
    heading = before.yaw_rad + dyaw / 2
    dx, dy = after.x_m - before.x_m, after.y_m - before.y_m
    along = dx * math.cos(heading) + dy * math.sin(heading)
    return Motion(along / duration_s, math.degrees(dyaw) / duration_s)


def _straight(m: Motion) -> bool:
    return abs(m.yaw_rate_dps) < STRAIGHT_DPS


def _forward(m: Motion) -> bool:
    return m.speed_mps > MOVING_MPS


def _backward(m: Motion) -> bool:
    return m.speed_mps < -MOVING_MPS


def _slow_turn(rate_dps: float) -> bool:
    return STRAIGHT_DPS < rate_dps < FAST_TURN_DPS


@dataclass(frozen=True)
class Task:
    """A basic task: its name, when a step achieves it, and a fixed action (thesis units
    [left, right]) that achieves it on the calibrated robot, as in Fig 4.4."""

    name: str
    achieved: Callable[[Motion], bool]
    ideal_action: tuple[float, float]
    doc: str


_TASK_LIST = [
    # §3.6 three tasks
    Task("straight", lambda m: _forward(m) and _straight(m), (1.18, 1.18), "go straight ahead"),
    # left / right are also two of h-DDPG's four skills (§5.5)
    Task("left", lambda m: m.yaw_rate_dps > STRAIGHT_DPS, (-0.29, 0.89), "turn left"),
    Task("right", lambda m: m.yaw_rate_dps < -STRAIGHT_DPS, (0.89, -0.29), "turn right"),
    # §4.5 six tasks (forward / backward are also h-DDPG skills)
    Task("forward", lambda m: _forward(m) and _straight(m), (1.18, 1.18), "go forward"),
    Task("backward", lambda m: _backward(m) and _straight(m), (-1.18, -1.18), "go backward"),
    Task(
        "forward_left",
        lambda m: _forward(m) and m.yaw_rate_dps > STRAIGHT_DPS,
        (0.6, 1.2),
        "move forward bending left",
    ),
    Task(
        "forward_right",
        lambda m: _forward(m) and m.yaw_rate_dps < -STRAIGHT_DPS,
        (1.2, 0.6),
        "move forward bending right",
    ),
    Task(
        "reverse_left",
        lambda m: _backward(m) and m.yaw_rate_dps < -STRAIGHT_DPS,
        (-0.6, -1.2),
        "reverse, rear swinging left",
    ),
    Task(
        "reverse_right",
        lambda m: _backward(m) and m.yaw_rate_dps > STRAIGHT_DPS,
        (-1.2, -0.6),
        "reverse, rear swinging right",
    ),
    # §3.7 twelve tasks
    Task(
        "forward_fast",
        lambda m: m.speed_mps > FAST_MPS and _straight(m),
        (1.5, 1.5),
        "go forward faster than 0.22 m/s",
    ),
    Task(
        "forward_slow",
        lambda m: MOVING_MPS < m.speed_mps < SLOW_MPS and _straight(m),
        (0.5, 0.5),
        "go forward slower than 0.18 m/s",
    ),
    Task(
        "backward_fast",
        lambda m: m.speed_mps < -FAST_MPS and _straight(m),
        (-1.5, -1.5),
        "go backward faster than 0.22 m/s",
    ),
    Task(
        "backward_slow",
        lambda m: -SLOW_MPS < m.speed_mps < -MOVING_MPS and _straight(m),
        (-0.5, -0.5),
        "go backward slower than 0.18 m/s",
    ),
    Task(
        "forward_left_slow",
        lambda m: _forward(m) and _slow_turn(m.yaw_rate_dps),
        (0.6, 1.2),
        "forward-left, turning slower than 25 °/s",
    ),
    Task(
        "forward_left_fast",
        lambda m: _forward(m) and m.yaw_rate_dps > FAST_TURN_DPS,
        (0.2, 1.8),
        "forward-left, turning faster than 25 °/s",
    ),
    Task(
        "forward_right_slow",
        lambda m: _forward(m) and _slow_turn(-m.yaw_rate_dps),
        (1.2, 0.6),
        "forward-right, turning slower than 25 °/s",
    ),
    Task(
        "forward_right_fast",
        lambda m: _forward(m) and m.yaw_rate_dps < -FAST_TURN_DPS,
        (1.8, 0.2),
        "forward-right, turning faster than 25 °/s",
    ),
    Task(
        "reverse_left_slow",
        lambda m: _backward(m) and _slow_turn(-m.yaw_rate_dps),
        (-0.6, -1.2),
        "reverse-left, turning slower than 25 °/s",
    ),
    Task(
        "reverse_left_fast",
        lambda m: _backward(m) and m.yaw_rate_dps < -FAST_TURN_DPS,
        (-0.2, -1.8),
        "reverse-left, turning faster than 25 °/s",
    ),
    Task(
        "reverse_right_slow",
        lambda m: _backward(m) and _slow_turn(m.yaw_rate_dps),
        (-1.2, -0.6),
        "reverse-right, turning slower than 25 °/s",
    ),
    Task(
        "reverse_right_fast",
        lambda m: _backward(m) and m.yaw_rate_dps > FAST_TURN_DPS,
        (-1.8, -0.2),
        "reverse-right, turning faster than 25 °/s",
    ),
]
TASKS: dict[str, Task] = {t.name: t for t in _TASK_LIST}

TASK_SETS: dict[str, tuple[str, ...]] = {
    "basic3": ("straight", "left", "right"),
    "basic6": (
        "forward",
        "backward",
        "forward_left",
        "forward_right",
        "reverse_left",
        "reverse_right",
    ),
    "basic12": (
        "forward_fast",
        "forward_slow",
        "backward_fast",
        "backward_slow",
        "forward_left_slow",
        "forward_left_fast",
        "forward_right_slow",
        "forward_right_fast",
        "reverse_left_slow",
        "reverse_left_fast",
        "reverse_right_slow",
        "reverse_right_fast",
    ),
    # h-DDPG's four basic skills (§5.5), in the order of info["rewards"] of compound envs
    "skills4": ("forward", "backward", "left", "right"),
}

SKILL_ACTIONS: dict[str, tuple[float, float]] = {
    name: TASKS[name].ideal_action for name in TASK_SETS["skills4"]
}
"""The four fixed actions of the DQN baseline (§5.8), thesis units: [1.18, 1.18] forward,
[-1.18, -1.18] backward, [-0.29, 0.89] left, [0.89, -0.29] right."""


def task_names(task_set: str, incompetent_actor: bool = False) -> tuple[str, ...]:
    """The fixed task order of a set, with "incompetent" appended when asked."""
    names = TASK_SETS[task_set]
    return (*names, INCOMPETENT) if incompetent_actor else names


def reward_vector(names: Sequence[str], motion: Motion, rng: np.random.Generator) -> np.ndarray:
    """float32 vector: 1 where the step achieved the task, else 0. The incompetent task
    draws a random 0/1 from ``rng`` (the env's np_random, so episodes stay seeded)."""
    out = np.zeros(len(names), dtype=np.float32)
    for i, name in enumerate(names):
        if name == INCOMPETENT:
            out[i] = float(rng.integers(0, 2))
        elif TASKS[name].achieved(motion):
            out[i] = 1.0
    return out
