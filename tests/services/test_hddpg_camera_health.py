"""Guard: h-DDPG's meta critic keeps seeing through the camera (issue: "a meta critic
that sees"). Real ApproachObject frames, the real learner and replay, in one process
(``services.inprocess``): a few hundred updates after learning starts, the default
config keeps the shared conv and the meta critic's FC layers alive and its Q depends on
the state; Table 5-1 taken literally (L2 in the gradient before Adam, pixels in [0, 1])
collapses within the same updates — so this test demonstrably detects the collapse.
"""

from __future__ import annotations

import pytest
import torch

from agents.common import health
from services.config import load_experiment
from services.inprocess import InProcessLoop

UPDATES = 300
SHORT = ["learner.min_replay=300", "run.episodes=100"]
WATCHED = ("conv1", "conv2", "conv3", "meta_fc1", "meta_fc2")


def final_health(config: str) -> dict[str, float]:
    """One torch thread, so the update's branches take the second core (the learner
    service's default; 1.45x the sequential update, bench/update_overlap.py)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    loop = InProcessLoop(load_experiment(config, overrides=SHORT))
    try:
        assert loop.core.learner.branches.parallel
        result = loop.run(updates=UPDATES, health_every=UPDATES)
    finally:
        loop.close()
        torch.set_num_threads(threads)
    return result.health()[-1]


@pytest.mark.slow  # 2-6 min each on the 2-core machine
@pytest.mark.timeout(900)
def test_default_h_ddpg_keeps_its_shared_conv_and_meta_critic_alive():
    h = final_health("configs/default.toml")
    alive = {layer: h[f"alive.{layer}"] for layer in WATCHED}
    # the shared conv and the first meta FC layer well alive; the second (256 units, the
    # thinnest, 4-16 % in the distributed runs) not gone; the meta Q depends on the state
    assert all(alive[layer] >= 2 * health.DEAD_BELOW for layer in WATCHED[:4]), alive
    assert alive["meta_fc2"] > 0.0, alive
    assert h["meta_q.advantage_spread"] > health.BLIND_BELOW / 10, h["meta_q.advantage_spread"]


@pytest.mark.slow  # 2-6 min each on the 2-core machine
@pytest.mark.timeout(900)
def test_table_5_1_literal_l2_and_pixels_collapse_the_meta_critic():
    h = final_health("configs/hddpg_approach_object_table51.toml")
    dead = [layer for layer in WATCHED if h[f"alive.{layer}"] < health.DEAD_BELOW]
    assert dead, {layer: h[f"alive.{layer}"] for layer in WATCHED}
    assert any("dead" in w for w in health.warnings(h))
