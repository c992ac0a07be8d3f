"""Where one h-DDPG update's time goes by torch operator (``torch.profiler``): the learner
alone, batch 64, 4×64×64 uint8 frames + 6 sensors, one torch thread, branches sequential so
every operator is on one thread.

    .venv/bin/python bench/update_ops.py            # 20 profiled updates
    .venv/bin/python bench/update_ops.py --quick    # 5

Writes bench/results/update_ops.json (each operator family's share of self CPU time).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see bench/learner_updates.py

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from learner_updates import SPEC, machine, random_batch
from results_file import write_result
from torch.profiler import ProfilerActivity, profile

from agents.common.device import configure_cpu
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.learning import HDDPGLearner

FAMILIES = {
    "convolution forward": ("aten::mkldnn_convolution",),
    "convolution backward": ("aten::convolution_backward",),
    "matrix products": ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"),
    "copies and conversions": ("aten::copy_", "aten::_to_copy"),
    "Adam": ("aten::_fused_adam_", "Optimizer.step#Adam.step"),
    "ReLU and its backward": ("aten::relu_", "aten::clamp_min_", "aten::threshold_backward"),
    "soft updates": ("aten::lerp_",),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 profiled updates")
    args = parser.parse_args(argv)
    configure_cpu(1)
    n = 5 if args.quick else 20

    from rich.console import Console
    from rich.table import Table

    rng = np.random.default_rng(0)
    learner = HDDPGLearner(HDDPGConfig(), SPEC, "cpu")
    batches = [random_batch(4, rng) for _ in range(4)]
    for b in batches:
        learner.update(b)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i in range(n):
            learner.update(batches[i % len(batches)])
    self_us: Counter[str] = Counter()
    for event in prof.key_averages():
        family = next((f for f, ops in FAMILIES.items() if event.key in ops), "everything else")
        self_us[family] += event.self_cpu_time_total
    total = sum(self_us.values())
    share = {f: v / total for f, v in self_us.most_common()}

    table = Table(title=f"h-DDPG update by torch operator ({n} updates, one thread)")
    table.add_column("operators")
    table.add_column("share of self CPU time", justify="right")
    for family, s in share.items():
        table.add_row(family, f"{100 * s:.1f} %")
    table.add_row("ms per update", f"{total / n / 1000:.1f}")
    Console().print(table)
    figures = {
        **{f"{k}.share": round(v, 4) for k, v in share.items()},
        "ms_per_update": round(total / n / 1000, 2),
    }
    convs = share.get("convolution forward", 0.0) + share.get("convolution backward", 0.0)
    write_result("update_ops", figures, {"convolutions_share": round(convs, 4)}, machine(),
                 quick=args.quick)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
