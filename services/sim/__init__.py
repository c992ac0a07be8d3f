"""The simulated Pioneer 3AT, its world, tasks and scenarios, as Gymnasium environments.

``import services.sim`` registers the six ids (``hddpg/P3AT-Basic3-v0`` ...
``hddpg/P3AT-DoorwayEscape-v0``) without importing pybullet. Build an env with
``make_env("ApproachTarget", EnvConfig(...))`` or ``gymnasium.make(id, **options)``.
See services/sim/README.md.
"""

from services.sim.config import EnvConfig
from services.sim.registry import (
    COMPOUND_SCENARIOS,
    SCENARIOS,
    env_id,
    make_env,
    register_envs,
    scenario_name,
)

register_envs()

__all__ = [
    "COMPOUND_SCENARIOS",
    "SCENARIOS",
    "EnvConfig",
    "env_id",
    "make_env",
    "register_envs",
    "scenario_name",
]
