"""``hddpg params``: parameter counts of our networks against the thesis's Fig 3.2 and 4.2.

The thesis's figures (Fig 3.2: ~1,060,000 → ~292,000, −72.5 % for single-task DDPG;
Fig 4.2: −81.6 % at 3 tasks, −85.1 % at 12) are reproduced exactly by one reading:
count only the two hidden fully connected layers of every network (input → 400 → 300,
weights and biases), fed by the flattened 64×4×4 = 1024 conv features (original CNN)
or the 64 pooled features (proposed). The complete networks the thesis describes —
convs, the mlpconv's 1×1 layers, output layers, the critic's action input, sensors —
have more parameters and a smaller relative reduction; the table shows both.
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import dataclass

from agents.common.layers import count_parameters
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig, Network, Sharing
from agents.ddpg.networks import DDPGNetworks
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.networks import HDDPGNetworks
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.networks import MultiDDPGNetworks

FLAT_FEATURES = 64 * 4 * 4  # 64 maps of 4×4 after 64→15→6→4 (no padding)
POOLED_FEATURES = 64
TASK_COUNTS = (1, 3, 6, 12)
THESIS_SINGLE = (1_060_000, 292_000, 72.5)
THESIS_MULTI = {1: 72.5, 3: 81.6, 12: 85.1}

EXPLANATION = """\
How to read this table
  thesis reading  counts only the two hidden fully connected layers (input→400→300,
                  weights+biases) of every network, fed by 1024 flattened conv features
                  (original CNN, 64 maps × 4×4 after 64→15→6→4) or 64 pooled features
                  (proposed). Single task: 2 × (1024·400+400 + 400·300+300) = 1,060,600
                  vs 2 × (64·400+400 + 400·300+300) = 292,600, −72.4 % (the thesis's
                  72.5 % is (1,060,000 − 292,000)/1,060,000 from its rounded figures).
                  G tasks: 2G such networks vs G+1 (one critic + G actors, all FC
                  400-300 as Fig 4.2 assumes): −81.6 % at 3 tasks and −85.1 % at 12,
                  exactly the thesis's figures.
  described       the complete networks as the thesis describes them, counted from the
                  torch modules we train: conv layers (≈76 k per conv part; +8.3 k for the
                  mlpconv's two 1×1 layers), output layers, the critic's action input at
                  its second layer, the 6 sensors when fused. For one task the described
                  reduction is smaller (the conv part and output layers are a cost both
                  networks pay); for G tasks it is larger, because §4.4's actors are
                  FC 300-200 (not Fig 4.2's assumed 400-300) and one conv part serves the
                  critic and all G actors.
"""


def fc_hidden(in_dim: int, hidden: tuple[int, ...] = (400, 300)) -> int:
    """Weights and biases of the hidden fully connected layers only."""
    dims = [in_dim, *hidden]
    return sum(a * b + b for a, b in itertools.pairwise(dims))


def reduction(before: int, after: int) -> float:
    return 100.0 * (1.0 - after / before)


def thesis_reading(n_tasks: int) -> tuple[int, int]:
    """(G DDPG agents with the original CNN, one multi-DDPG agent), hidden FC layers only."""
    return 2 * n_tasks * fc_hidden(FLAT_FEATURES), (n_tasks + 1) * fc_hidden(POOLED_FEATURES)


def ddpg_params(
    frames: int, *, network: Network, sharing: Sharing, sensor_fusion: bool = True
) -> int:
    config = DDPGConfig(network=network, sharing=sharing, sensor_fusion=sensor_fusion)
    return count_parameters(DDPGNetworks(config, ObsSpec(frames, True)))


def multi_ddpg_params(frames: int, n_tasks: int) -> int:
    return count_parameters(
        MultiDDPGNetworks(MultiDDPGConfig(n_actors=n_tasks), ObsSpec(frames, True))
    )


@dataclass(frozen=True)
class Row:
    label: str
    before: int | None
    after: int | None
    reduction_pct: float
    thesis_pct: float | None = None


def single_task_rows(frames: int = 3) -> list[Row]:
    """Fig 3.2: one DDPG agent, original CNN vs proposed network."""
    orig = ddpg_params(frames, network="original_cnn", sharing="none", sensor_fusion=False)
    prop = ddpg_params(frames, network="proposed", sharing="none", sensor_fusion=False)
    orig_37 = ddpg_params(frames, network="original_cnn", sharing="none")
    prop_37 = ddpg_params(frames, network="proposed", sharing="critic_only")
    t_orig, t_prop = thesis_reading(1)
    return [
        Row("thesis, Fig 3.2 (rounded)", THESIS_SINGLE[0], THESIS_SINGLE[1], THESIS_SINGLE[2]),
        Row("thesis reading (hidden FC only)", t_orig, t_prop, reduction(t_orig, t_prop), 72.5),
        Row("described: no sensors, no sharing", orig, prop, reduction(orig, prop)),
        Row(
            "described: §3.7 (+sensors, shared conv)",
            orig_37,
            prop_37,
            reduction(orig_37, prop_37),
        ),
    ]


def multi_task_rows(frames: int = 3) -> list[tuple[int, Row, Row]]:
    """Fig 4.2: G DDPG agents (original CNN) vs one multi-DDPG agent, per task count."""
    out = []
    single = ddpg_params(frames, network="original_cnn", sharing="none")
    for g in TASK_COUNTS:
        t_before, t_after = thesis_reading(g)
        d_before, d_after = g * single, multi_ddpg_params(frames, g)
        out.append(
            (
                g,
                Row(
                    "thesis reading",
                    t_before,
                    t_after,
                    reduction(t_before, t_after),
                    THESIS_MULTI.get(g),
                ),
                Row("described (§4.4 nets)", d_before, d_after, reduction(d_before, d_after)),
            )
        )
    return out


def hddpg_breakdown(frames: int = 4, n_actors: int = 4) -> dict[str, int]:
    """Parameters of each part of the h-DDPG agent (§5.5) and its total."""
    net = HDDPGNetworks(HDDPGConfig(n_actors=n_actors), ObsSpec(frames, True))
    a = net.acting
    assert a.shared_conv is not None and a.basic_mlpconv is not None  # built for images
    parts = {
        "shared conv (3 layers)": count_parameters(a.shared_conv),
        "meta critic (FC 512-256-G)": count_parameters(a.meta_critic),
        "basic mlpconv": count_parameters(a.basic_mlpconv),
        "basic critic (FC 300-300-G)": count_parameters(net.basic_critic),
        f"{n_actors} actors (FC 200-150-2 each)": count_parameters(a.actors),
    }
    parts["total"] = count_parameters(net)
    parts[f"{n_actors} separate DDPG agents (original CNN, +sensors)"] = n_actors * ddpg_params(
        frames, network="original_cnn", sharing="none"
    )
    return parts


def _fmt(n: int | None) -> str:
    return "—" if n is None else f"{n:,}"


def _pct(p: float | None) -> str:
    return "—" if p is None else f"−{p:.1f} %"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hddpg params",
        description="Parameter counts of the DDPG, multi-DDPG and h-DDPG networks side by "
        "side with the thesis's Fig 3.2 and Fig 4.2, and how to read the difference.",
    )
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args(argv)

    single, multi, hddpg = single_task_rows(), multi_task_rows(), hddpg_breakdown()
    if args.json:
        print(
            json.dumps(
                {
                    "single_task": [r.__dict__ for r in single],
                    "multi_task": {
                        str(g): {"thesis_reading": t.__dict__, "described": d.__dict__}
                        for g, t, d in multi
                    },
                    "hddpg": hddpg,
                },
                indent=2,
            )
        )
        return 0

    from rich.console import Console
    from rich.table import Table

    console = Console(width=max(100, Console().width))
    t1 = Table(title="Single-task DDPG (Fig 3.2), 3 frames of 64×64")
    for col in ("", "original CNN", "proposed", "reduction", "thesis"):
        t1.add_column(col, justify="right" if col else "left")
    for r in single:
        t1.add_row(
            r.label, _fmt(r.before), _fmt(r.after), _pct(r.reduction_pct), _pct(r.thesis_pct)
        )
    console.print(t1)

    t2 = Table(title="G tasks (Fig 4.2): G DDPG agents (original CNN) vs one multi-DDPG agent")
    for col in ("G", "reading", "G × DDPG", "multi-DDPG", "reduction", "thesis"):
        t2.add_column(col, justify="left" if col == "reading" else "right")
    for g, t, d in multi:
        for r in (t, d):
            t2.add_row(
                str(g),
                r.label,
                _fmt(r.before),
                _fmt(r.after),
                _pct(r.reduction_pct),
                _pct(r.thesis_pct),
            )
    console.print(t2)

    t3 = Table(title="h-DDPG with 4 actors (§5.5), 4 frames of 64×64, described layers")
    t3.add_column("part")
    t3.add_column("parameters", justify="right")
    for k, v in hddpg.items():
        t3.add_row(k, _fmt(v))
    console.print(t3)
    total, separate = hddpg["total"], list(hddpg.values())[-1]
    console.print(
        f"h-DDPG (4 actors, meta critic included) vs 4 separate DDPG agents: "
        f"{_pct(reduction(separate, total))}\n"
    )
    print(EXPLANATION)
    return 0


if __name__ == "__main__":
    from hddpg.entry import run_entry

    raise SystemExit(run_entry(main))
