"""Physics settings shared by every env, the pictures and the benchmark: one place.

``CONTROL_PERIOD_S`` is the simulated time one env step lasts. 0.5 s is read off the
thesis: in Fig 3.4 consecutive front-range readings of a robot driving at ~1.2 thesis
units (~0.26 m/s) grow by ~0.13 m per step. At 0.26 m/s and 27.7 °/s one step moves the
robot 0.13 m or turns it ~14°, so the compound scenarios take ~10-25 steps in a 4 m
arena (measured with the scripted controller; see services/sim/README.md).

The engine runs a fixed 1/240 s step with pyramid (not cone) friction: with cone
friction a skid-steer robot hardly turns. 10 solver iterations are enough for a robot
that only touches the floor (any other contact ends the episode) and cost about half of
the default 50; the friction constants in robot.py are calibrated for exactly these
settings, so change them together.
"""

from __future__ import annotations

TIME_STEP_S = 1.0 / 240.0
CONTROL_PERIOD_S = 0.5
SUBSTEPS_PER_STEP = round(CONTROL_PERIOD_S / TIME_STEP_S)  # 120
SOLVER_ITERATIONS = 10
GRAVITY_MPS2 = 9.81
FLOOR_LATERAL_FRICTION = 1.0


def connect() -> int:
    """A new headless pybullet client configured with the settings above; returns its id."""
    import pybullet as p

    client = p.connect(p.DIRECT)
    p.setGravity(0.0, 0.0, -GRAVITY_MPS2, physicsClientId=client)
    p.setPhysicsEngineParameter(
        fixedTimeStep=TIME_STEP_S,
        numSubSteps=0,
        numSolverIterations=SOLVER_ITERATIONS,
        enableConeFriction=0,
        deterministicOverlappingPairs=1,
        physicsClientId=client,
    )
    return client
