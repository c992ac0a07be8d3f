"""The simulated Pioneer 3AT, its world, tasks and scenarios, as Gymnasium environments.

``import services.sim`` registers the six ids (``hddpg/P3AT-Basic3-v0`` ...
``hddpg/P3AT-DoorwayEscape-v0``) without importing pybullet. Build an env with
``make_env("ApproachTarget", EnvConfig(...))`` or ``gymnasium.make(id, **options)``.
What each scenario is (names, tasks, shapes) is ``scenarios/``, which needs no
pybullet; see services/sim/README.md.
"""

from scenarios.catalogue import COMPOUND_SCENARIOS, SCENARIOS, env_id, scenario_name
from scenarios.config import EnvConfig
from services.sim.registry import make_env, register_envs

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
