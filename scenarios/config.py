"""``EnvConfig``: every setting of the simulated environments, in one frozen dataclass.

Loadable from an experiment file's table with ``hddpg.config.from_mapping(EnvConfig, t)``
and passed to ``services.sim.make_env`` or, field by field, to ``gymnasium.make``.
Pure Python: importing it does not import pybullet.
"""

from __future__ import annotations

from dataclasses import dataclass

from hddpg.errors import ConfigError

MAX_FRAME_STACK = 8


@dataclass(frozen=True)
class EnvConfig:
    """Settings of one environment. ``None`` means "the scenario's thesis default".

    task: basic-task envs only: the task whose reward is the scalar reward (default: the
        first of the set). Compound envs reward the meta task and reject a task.
    frame_stack: camera frames per observation, oldest first (None: 3 for the basic
        tasks as in §3/§4, 4 for the compound scenarios as in §5.5).
    image: False drops the camera (observation has only "sensors"): fast experiments.
    punishment: basic reward on a crash or tip for basic-task envs (-1 in §3, -0.5 in
        §4); for compound envs the basic critic's punishment, on tipping only (§5.3.1).
    meta_reward: compound success reward (§5.6.2: 10; the §5.4 sweep varies it).
    meta_punishment: compound crash reward (thesis gives no value; -5 fits Table 5-2).
    meta_step_penalty: added to the meta reward on every other step (§5.3.1, "small").
    incompetent_actor: add the task "incompetent" (random 0/1 reward, §4.6/§5.7) at the
        end of the task list.
    max_steps: steps per episode before truncation (None: 100 basic, Table 4-1; 50
        compound, Table 5-1).
    stuck_steps: consecutive steps commanding motion without moving that count as stuck
        (§5.5; truncated without punishment); 0 turns the check off.
    skills: compound envs: h-DDPG's four skill rewards — "skills4_58" (default) rewards
        each skill at the speeds §5.8 reports for the thesis's learned skills (0.18-0.35
        m/s straight, 15-40 °/s turning), "skills4" at any speed (the actors then
        saturate at 1.1 m/s and ~245 °/s; docs/REPRODUCTION.md).
    seed: seed of the first ``reset()`` called without one.
    """

    task: str | None = None
    frame_stack: int | None = None
    image: bool = True
    punishment: float = -0.5
    meta_reward: float = 10.0
    meta_punishment: float = -5.0
    meta_step_penalty: float = -0.01
    incompetent_actor: bool = False
    max_steps: int | None = None
    stuck_steps: int = 6
    seed: int | None = None
    skills: str = "skills4_58"

    def __post_init__(self) -> None:
        if self.frame_stack is not None and not 1 <= self.frame_stack <= MAX_FRAME_STACK:
            raise ConfigError(
                f"frame_stack: expected an integer in 1..{MAX_FRAME_STACK}, got {self.frame_stack}"
            )
        if self.skills not in ("skills4", "skills4_58"):
            raise ConfigError(f"skills: expected 'skills4_58' or 'skills4', got {self.skills!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"max_steps: expected a positive integer, got {self.max_steps}")
        if self.stuck_steps < 0:
            raise ConfigError(f"stuck_steps: expected 0 or more, got {self.stuck_steps}")
        if self.seed is not None and self.seed < 0:
            raise ConfigError(f"seed: expected a non-negative integer, got {self.seed}")
