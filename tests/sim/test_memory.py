"""Resets restore a saved state instead of rebuilding: memory must not grow."""

from __future__ import annotations

import os

from services.sim import make_env

CHUNK_RESETS = 250
LEAK_PER_RESET_KIB = 2.0
"""What a leak looks like: rebuilding the world on reset leaked far more per reset than
this (the reason resets restore a saved state); allocator noise does not recur."""


def _rss_kib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1024


def test_resets_do_not_grow_memory_once_warm():
    """Resets in chunks of 250 until one chunk grows resident memory by less than 2 KiB
    a reset (at most 4 chunks, 1 000 resets): memory that grows with every reset never
    gets there; the one-off growth of a warming allocator, however large on a busy
    machine, does not come back."""
    env = make_env("DoorwayEscape")  # with the camera: each reset renders a frame
    growth = []
    try:
        for seed in range(50):
            env.reset(seed=seed)
        seed = 50
        while len(growth) < 4:
            before = _rss_kib()
            for _ in range(CHUNK_RESETS):
                env.reset(seed=seed)
                seed += 1
            growth.append(_rss_kib() - before)
            if growth[-1] < LEAK_PER_RESET_KIB * CHUNK_RESETS:
                break
    finally:
        env.close()
    assert growth[-1] < LEAK_PER_RESET_KIB * CHUNK_RESETS, (
        f"resident memory grew in every chunk of {CHUNK_RESETS} resets: "
        + ", ".join(f"{g / 1024:.1f} MiB" for g in growth)
    )
