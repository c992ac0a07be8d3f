"""Resets restore a saved state instead of rebuilding: memory must not grow."""

from __future__ import annotations

import os

from services.sim import make_env


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_a_thousand_resets_do_not_grow_memory_beyond_a_few_mib():
    env = make_env("DoorwayEscape")  # with the camera: each reset renders a frame
    try:
        for seed in range(50):
            env.reset(seed=seed)
        before = _rss_mib()
        for seed in range(1000):
            env.reset(seed=seed)
        grown = _rss_mib() - before
    finally:
        env.close()
    assert grown < 4.0, f"resident memory grew by {grown:.1f} MiB over 1000 resets"
