"""Scenario names, Gymnasium ids and ``make_env``, without importing pybullet.

Six environments, registered by ``import services.sim`` with string entry points (the
env modules, and pybullet with them, load only when an env is made):

=================  ===============================  ==========================
scenario           Gymnasium id                     thesis
=================  ===============================  ==========================
Basic3             hddpg/P3AT-Basic3-v0             §3.6, §4.5 (3 tasks)
Basic6             hddpg/P3AT-Basic6-v0             §4.5, §4.6 (6 tasks)
Basic12            hddpg/P3AT-Basic12-v0            §3.7, §4.5 (12 tasks)
ApproachObject     hddpg/P3AT-ApproachObject-v0     §5.5 scenario 1
ApproachTarget     hddpg/P3AT-ApproachTarget-v0     §5.5 scenario 2
DoorwayEscape      hddpg/P3AT-DoorwayEscape-v0      §5.5 scenario 3
=================  ===============================  ==========================
"""

from __future__ import annotations

import importlib
from typing import Any

from hddpg.errors import ConfigError
from services.sim.config import EnvConfig

ENTRY_POINTS: dict[str, str] = {
    "Basic3": "services.sim.env:Basic3Env",
    "Basic6": "services.sim.env:Basic6Env",
    "Basic12": "services.sim.env:Basic12Env",
    "ApproachObject": "services.sim.scenarios:ApproachObjectEnv",
    "ApproachTarget": "services.sim.scenarios:ApproachTargetEnv",
    "DoorwayEscape": "services.sim.scenarios:DoorwayEscapeEnv",
}
SCENARIOS: tuple[str, ...] = tuple(ENTRY_POINTS)
COMPOUND_SCENARIOS: tuple[str, ...] = ("ApproachObject", "ApproachTarget", "DoorwayEscape")


def env_id(scenario: str) -> str:
    """Gymnasium id of a scenario: "Basic3" -> "hddpg/P3AT-Basic3-v0"."""
    return f"hddpg/P3AT-{scenario_name(scenario)}-v0"


def scenario_name(scenario_or_id: str) -> str:
    """The canonical scenario name of a name or id, case-insensitive; ConfigError if none."""
    s = scenario_or_id.strip()
    if s.startswith("hddpg/P3AT-") and s.endswith("-v0"):
        s = s[len("hddpg/P3AT-") : -len("-v0")]
    for name in SCENARIOS:
        if name.lower() == s.lower():
            return name
    raise ConfigError(
        f"scenario: expected one of {', '.join(SCENARIOS)} (or its id), got {scenario_or_id!r}"
    )


def register_envs() -> None:
    """Register the six ids with Gymnasium (idempotent). The envs end their own episodes
    (``max_steps``), so no TimeLimit wrapper is added."""
    import gymnasium as gym

    for name, entry in ENTRY_POINTS.items():
        if f"hddpg/P3AT-{name}-v0" not in gym.registry:
            gym.register(id=f"hddpg/P3AT-{name}-v0", entry_point=entry)


def make_env(
    scenario_or_id: str,
    config: EnvConfig | None = None,
    *,
    render_mode: str | None = None,
    **options: Any,
):
    """Build a scenario's env directly (no Gymnasium wrappers) from an EnvConfig, with
    keyword ``options`` overriding its fields. Returns a ``gymnasium.Env``."""
    module, cls = ENTRY_POINTS[scenario_name(scenario_or_id)].split(":")
    env_cls = getattr(importlib.import_module(module), cls)
    return env_cls(config, render_mode=render_mode, **options)
