"""Fixtures of the service tests (helpers: service_testing.py)."""

from __future__ import annotations

import pytest

from services.config import Experiment, load_experiment

SMOKE = "configs/smoke.toml"


@pytest.fixture(scope="session")
def smoke() -> Experiment:
    return load_experiment(SMOKE)
