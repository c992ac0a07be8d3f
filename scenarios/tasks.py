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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

MOVING_MPS = 0.05
STRAIGHT_DPS = 5.0
SLOW_MPS = 0.18
FAST_MPS = 0.22
FAST_TURN_DPS = 25.0

INCOMPETENT = "incompetent"


class Pose(Protocol):
    """Where the robot stands on the floor (``services.sim.robot.Pose2D`` is one)."""

    @property
    def x_m(self) -> float: ...
    @property
    def y_m(self) -> float: ...
    @property
    def yaw_rad(self) -> float: ...


@dataclass(frozen=True)
class Motion:
    """What the robot did over one step."""

    speed_mps: float  # signed forward speed
    yaw_rate_dps: float  # + = counter-clockwise (left)


def measure_motion(before: Pose, after: Pose, duration_s: float) -> Motion:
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


INF = math.inf
ANY = (-INF, INF)
STRAIGHT = (-STRAIGHT_DPS, STRAIGHT_DPS)
FORWARD = (MOVING_MPS, INF)
BACKWARD = (-INF, -MOVING_MPS)


@dataclass(frozen=True)
class Task:
    """A basic task: a step achieves it when its speed and yaw rate both lie strictly
    inside the task's open intervals; ``ideal_action`` (thesis units [left, right])
    achieves it on the calibrated robot, as in Fig 4.4."""

    name: str
    speed_mps: tuple[float, float]
    yaw_rate_dps: tuple[float, float]
    ideal_action: tuple[float, float]
    doc: str

    def achieved(self, m: Motion) -> bool:
        (s0, s1), (y0, y1) = self.speed_mps, self.yaw_rate_dps
        return s0 < m.speed_mps < s1 and y0 < m.yaw_rate_dps < y1


_S, _F = STRAIGHT_DPS, FAST_TURN_DPS  # short names for the table
_TASK_LIST = [
    # §3.6 three tasks; left / right are also two of h-DDPG's four skills (§5.5)
    Task("straight", FORWARD, STRAIGHT, (1.18, 1.18), "go straight ahead"),
    Task("left", ANY, (_S, INF), (-0.29, 0.89), "turn left"),
    Task("right", ANY, (-INF, -_S), (0.89, -0.29), "turn right"),
    # §4.5 six tasks (forward / backward are also h-DDPG skills)
    Task("forward", FORWARD, STRAIGHT, (1.18, 1.18), "go forward"),
    Task("backward", BACKWARD, STRAIGHT, (-1.18, -1.18), "go backward"),
    Task("forward_left", FORWARD, (_S, INF), (0.6, 1.2), "move forward bending left"),
    Task("forward_right", FORWARD, (-INF, -_S), (1.2, 0.6), "move forward bending right"),
    Task("reverse_left", BACKWARD, (-INF, -_S), (-0.6, -1.2), "reverse, rear swinging left"),
    Task("reverse_right", BACKWARD, (_S, INF), (-1.2, -0.6), "reverse, rear swinging right"),
    # §3.7 twelve tasks
    Task("forward_fast", (FAST_MPS, INF), STRAIGHT, (1.5, 1.5), "forward faster than 0.22 m/s"),
    Task("forward_slow", (MOVING_MPS, SLOW_MPS), STRAIGHT, (0.5, 0.5), "forward under 0.18 m/s"),
    Task("backward_fast", (-INF, -FAST_MPS), STRAIGHT, (-1.5, -1.5), "back faster than 0.22 m/s"),
    Task("backward_slow", (-SLOW_MPS, -MOVING_MPS), STRAIGHT, (-0.5, -0.5), "back under 0.18 m/s"),
    Task("forward_left_slow", FORWARD, (_S, _F), (0.6, 1.2), "forward-left under 25 °/s"),
    Task("forward_left_fast", FORWARD, (_F, INF), (0.2, 1.8), "forward-left over 25 °/s"),
    Task("forward_right_slow", FORWARD, (-_F, -_S), (1.2, 0.6), "forward-right under 25 °/s"),
    Task("forward_right_fast", FORWARD, (-INF, -_F), (1.8, 0.2), "forward-right over 25 °/s"),
    Task("reverse_left_slow", BACKWARD, (-_F, -_S), (-0.6, -1.2), "reverse-left under 25 °/s"),
    Task("reverse_left_fast", BACKWARD, (-INF, -_F), (-0.2, -1.8), "reverse-left over 25 °/s"),
    Task("reverse_right_slow", BACKWARD, (_S, _F), (-1.2, -0.6), "reverse-right under 25 °/s"),
    Task("reverse_right_fast", BACKWARD, (_F, INF), (-1.8, -0.2), "reverse-right over 25 °/s"),
]
# h-DDPG's four skills at the speeds of §5.8: the thesis fixed DQN's actions at "the best
# quality skills learned by our h-DDPG actors" — 0.2606 m/s straight, 27.69 °/s turning
# ([-0.29, 0.89] also creeps forward at ~0.06 m/s). Rewarded only within these bands, a
# skill cannot saturate at ±5 units (1.1 m/s, ~245 °/s: 0.55 m or ~120° per 0.5 s step,
# coarser than the approach scenarios' success region of 0.35 m and ±30°).
SKILL_MPS = (0.18, 0.35)
SKILL_TURN_DPS = (15.0, 40.0)
SKILL_CREEP_MPS = (-0.15, 0.15)
_TASK_LIST += [
    Task("forward_58", SKILL_MPS, STRAIGHT, (1.18, 1.18), "forward at 0.18-0.35 m/s (§5.8)"),
    Task(
        "backward_58", (-SKILL_MPS[1], -SKILL_MPS[0]), STRAIGHT, (-1.18, -1.18),
        "backward at 0.18-0.35 m/s (§5.8)",
    ),
    Task("left_58", SKILL_CREEP_MPS, SKILL_TURN_DPS, (-0.29, 0.89), "turn left at 15-40 °/s"),
    Task(
        "right_58", SKILL_CREEP_MPS, (-SKILL_TURN_DPS[1], -SKILL_TURN_DPS[0]), (0.89, -0.29),
        "turn right at 15-40 °/s",
    ),
]  # fmt: skip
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
    # h-DDPG's four basic skills (§5.5), in the order of info["rewards"] of compound envs:
    # at any speed (the literal §5.5 names), or at the speeds of §5.8 (the default)
    "skills4": ("forward", "backward", "left", "right"),
    "skills4_58": ("forward_58", "backward_58", "left_58", "right_58"),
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
