"""The scenario catalogue is pure data that agrees with the envs it describes.

The learner reads observation shapes and task names from ``scenarios.catalogue``; if the
catalogue and a built env disagreed, replay and networks would be sized wrong — so every
scenario and every setting that changes a shape is checked against a real env.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.catalogue import CATALOGUE, COMPOUND_SCENARIOS, SCENARIOS, env_id, env_spec
from scenarios.config import EnvConfig
from services.sim import make_env

REPO = Path(__file__).resolve().parents[2]

VARIANTS = {
    "defaults": {},
    "image-free": {"image": False},
    "incompetent": {"incompetent_actor": True},
    "frames and steps": {"frame_stack": 2, "max_steps": 7},
}


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_spec_is_what_the_built_env_reports(scenario: str, variant: str) -> None:
    config = EnvConfig(**VARIANTS[variant])
    spec = env_spec(scenario, config)
    env = make_env(scenario, config)
    try:
        u = env.unwrapped
        assert spec.task_names == u.task_names
        assert spec.frame_stack == u.frame_stack
        assert spec.max_steps == u.max_steps
        assert spec.sensor_dim == env.observation_space["sensors"].shape[0]
        assert spec.image == ("image" in env.observation_space.spaces)
        if spec.image:
            assert env.observation_space["image"].shape[0] == spec.frame_stack
    finally:
        env.close()


def test_compound_scenarios_take_their_skills_from_the_config() -> None:
    assert set(COMPOUND_SCENARIOS) == {"ApproachObject", "ApproachTarget", "DoorwayEscape"}
    for name in COMPOUND_SCENARIOS:
        assert env_spec(name, EnvConfig()).task_names[0] == "forward_58"
        assert env_spec(name, EnvConfig(skills="skills4")).task_names[0] == "forward"
        assert (CATALOGUE[name].frame_stack, CATALOGUE[name].max_steps) == (4, 50)  # §5.5
    assert (CATALOGUE["Basic3"].frame_stack, CATALOGUE["Basic3"].max_steps) == (3, 100)
    assert env_id("basic6") == "hddpg/P3AT-Basic6-v0"


def test_the_learner_side_never_imports_pybullet() -> None:
    """Every experiment file loads and the learner core builds with pybullet blocked:
    ``sys.modules["pybullet"] = None`` turns any import of it into ImportError."""
    script = """
import sys
sys.modules["pybullet"] = None
sys.modules["pybullet_data"] = None
from pathlib import Path
import services.learner.service
from services.config import load_experiment
from services.learner.core import LearnerCore
for path in sorted(Path("configs").glob("*.toml")):
    exp = load_experiment(path)
LearnerCore(load_experiment(Path("configs/default.toml")))
print("no pybullet:", [m for m in sys.modules if m.startswith("services.sim.")])
"""
    out = subprocess.run(
        [sys.executable, "-c", script],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    # nothing of the simulator's env code was loaded either (only the pure registry)
    loaded = out.stdout.split("no pybullet:", 1)[1]
    for module in ("services.sim.env", "services.sim.world", "services.sim.robot"):
        assert module not in loaded
