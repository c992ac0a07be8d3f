"""What subnormal floats cost a learner: DDPG updates/s on camera-like frames with
flush-to-zero off (the baseline: torch's default) and on (what every hddpg process sets,
``agents.common.device.configure_cpu``), side by side in one process.

Frames with large flat regions — the arena's floor and walls — give the conv layers
tiny gradients; after a few hundred updates many values in the backward pass are
subnormal (|x| < 1.2e-38) and each multiply that meets one takes x86's slow path. In
``hddpg up configs/ddpg_approach_object.toml`` the learner fell to 2.2 updates/s. Here
one DDPG learner (Lillicrap settings, compound reward) trains ``warm`` updates on such
frames, then the same learner is timed with the flush off and on in interleaved rounds.
The parameters and Adam's state hold few subnormals (~1e-6 of their values, printed):
they arise in the backward pass's intermediate values.

    .venv/bin/python bench/denormals.py            # ~2 minutes on 2 cores
    .venv/bin/python bench/denormals.py --quick    # < 1 minute

Writes bench/results/denormals.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.common.batch import Batch
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig
from agents.ddpg.learning import DDPGLearner
from hddpg.machine import describe_machine

BATCH = 64
SPEC = ObsSpec(frame_stack=4, image=True)
OUT = Path(__file__).resolve().parent / "results" / "denormals.json"


def flat_batch(rng: np.random.Generator) -> Batch:
    """A batch of camera-like frames: two flat grey bands (floor, wall), little noise."""
    image = np.full((BATCH, 4, 64, 64), 120, dtype=np.uint8)
    image[:, :, 32:, :] = 90
    image[:, :, :, :2] = rng.integers(80, 130, (BATCH, 4, 64, 2), dtype=np.uint8)
    sensors = rng.uniform(0, 5, (BATCH, 6)).astype(np.float32)
    return Batch(
        image=image, sensors=sensors,
        action=rng.uniform(-1.2, 1.2, (BATCH, 2)).astype(np.float32),
        actor=np.zeros(BATCH, np.int64),
        rewards=np.zeros((BATCH, 1), np.float32),
        meta_reward=np.full(BATCH, -0.01, np.float32),
        next_image=image.copy(), next_sensors=sensors.copy(),
        terminated=rng.random(BATCH) < 0.02, truncated=np.zeros(BATCH, bool),
    )  # fmt: skip


def updates_per_s(learner: DDPGLearner, batches: list[Batch], n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        learner.update(batches[i % len(batches)])
    return n / (time.perf_counter() - t0)


def subnormal_fraction(learner: DDPGLearner) -> float:
    """Share of the learner's parameter and Adam-state values that are subnormal."""
    tiny = torch.finfo(torch.float32).tiny
    values = [p.detach() for p in learner.networks.parameters()]
    for owner in learner.owners.values():
        for state in owner.optimizer.state.values():
            values += [v for v in state.values() if torch.is_tensor(v) and v.dim() > 0]
    total = sum(v.numel() for v in values)
    sub = sum(int(((v != 0) & (v.abs() < tiny)).sum()) for v in values)
    return sub / max(1, total)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer updates (< 1 min)")
    args = parser.parse_args(argv)
    warm, n, rounds = (300, 10, 2) if args.quick else (600, 20, 3)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    batches = [flat_batch(rng) for _ in range(4)]
    cfg = DDPGConfig(reward="meta")
    fresh = DDPGLearner(cfg, SPEC, "cpu")
    torch.set_flush_denormal(False)
    updates_per_s(fresh, batches, 4)
    fresh_rate = updates_per_s(fresh, batches, n)
    learner = DDPGLearner(cfg, SPEC, "cpu")
    updates_per_s(learner, batches, warm)  # the flush off: subnormals accumulate
    share = subnormal_fraction(learner)
    best = {False: 0.0, True: 0.0}
    for _ in range(rounds):
        for flush in (False, True):
            torch.set_flush_denormal(flush)
            best[flush] = max(best[flush], updates_per_s(learner, batches, n))
    torch.set_flush_denormal(False)
    figures = {
        "fresh_updates_per_s": fresh_rate,
        f"after_{warm}_updates_per_s_flush_off": best[False],
        f"after_{warm}_updates_per_s_flush_on": best[True],
        "subnormal_fraction_of_state": share,
    }
    ratios = {"flush_on_vs_off": best[True] / best[False]}
    print(f"DDPG learner, batch {BATCH}, 1 thread, flat camera-like frames")
    print(f"{'':38s}{'updates/s':>10s}")
    print(f"{'fresh learner, flush off':38s}{fresh_rate:10.1f}")
    print(f"{f'after {warm} updates, flush off (baseline)':38s}{best[False]:10.1f}")
    print(f"{f'after {warm} updates, flush on (ours)':38s}{best[True]:10.1f}")
    print(f"subnormal share of parameters + Adam state: {share:.2e}")
    print(f"flush on vs off: {ratios['flush_on_vs_off']:.1f}x")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    result = {"figures": figures, "ratios": ratios, "machine": describe_machine()}
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
