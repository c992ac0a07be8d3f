"""Thesis action units vs the env's [-1, 1] actions (pure numpy, no pybullet)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from services.sim.units import (
    THESIS_ACTION_MAX,
    THESIS_UNIT_MPS,
    env_to_thesis,
    mps_to_thesis,
    thesis_to_env,
    thesis_to_mps,
)

finite = st.floats(-THESIS_ACTION_MAX, THESIS_ACTION_MAX, allow_nan=False, width=32)


def test_constants_are_the_thesis_scale():
    assert THESIS_ACTION_MAX == 5.0  # §3.5: actions in [-5, 5] ...
    assert THESIS_ACTION_MAX * THESIS_UNIT_MPS == 1.1  # ... spanning -1.1..1.1 m/s


@given(st.lists(finite, min_size=2, max_size=2))
def test_thesis_env_round_trip(action):
    env = thesis_to_env(action)
    assert env.dtype == np.float32 and np.all(np.abs(env) <= 1.0)
    np.testing.assert_allclose(env_to_thesis(env), action, atol=1e-5)


def test_out_of_range_actions_are_clipped():
    assert thesis_to_env([7.0, -9.0]).tolist() == [1.0, -1.0]
    assert env_to_thesis([2.0, -1.5]).tolist() == [5.0, -5.0]


def test_a_thesis_unit_is_0_22_mps_of_wheel_surface_speed():
    assert thesis_to_mps([1.18, -0.29]) == __import__("pytest").approx([0.2596, -0.0638])
    assert mps_to_thesis(0.22) == 1.0
