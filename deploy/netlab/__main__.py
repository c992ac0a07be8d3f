"""``python -m deploy.netlab run|cleanup``: one bounded lab run, or the removal of what
a killed one left behind (its namespaces, with their links, rules and processes).

    python -m deploy.netlab run --config configs/smoke.toml --sims 2 --rate 100mbit \\
        --loss 1 --window 60 --fault partition:sim0@10+30 --json out.json
    python -m deploy.netlab run --loopback ...       # the same services on 127.0.0.1
    python -m deploy.netlab cleanup
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any

from deploy.netlab.faults import parse_fault
from deploy.netlab.lab import Lab, LabRunError, Plan
from deploy.netlab.links import LabError, Shape, parse_rate, remove_leftovers
from deploy.netlab.report import summarise
from hddpg.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m deploy.netlab",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="one lab run: build, start, measure, stop, tear down")
    run.add_argument("--config", default="configs/smoke.toml", help="experiment (default smoke)")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="TABLE.KEY=VALUE",
        help="override the experiment (as hddpg up --set)",
    )
    run.add_argument("--sims", type=int, default=2, help="simulators (default 2)")
    run.add_argument("--rate", default=None, help="each simulator link's cap, e.g. 10mbit")
    run.add_argument("--loss", type=float, default=0.0, help="per-packet loss %% per direction")
    run.add_argument("--queue-ms", type=float, default=50.0, help="shaper queue (default 50 ms)")
    run.add_argument("--core-rate", default=None, help="learner/evaluator links' cap")
    run.add_argument("--warmup", type=float, default=10.0, help="seconds before the window")
    run.add_argument("--window", type=float, default=60.0, help="measured seconds (default 60)")
    run.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="partition:sim0@10+30, flap:sim1@5+60/3, router-cut@10+20",
    )
    run.add_argument("--partition-mode", default="down", help="down (default) or blackhole")
    run.add_argument("--loopback", action="store_true", help="no namespaces: the baseline")
    run.add_argument("--shm", action="store_true", help="loopback: Zenoh shared memory on")
    run.add_argument("--no-evaluator", action="store_true", help="leave the evaluator out")
    run.add_argument("--out", default=None, help="folder for logs, tap and report")
    run.add_argument("--json", default=None, help="write the report here too")
    sub.add_parser("cleanup", help="remove every lab namespace left behind (hddpgnl-*)")
    table = sub.add_parser("table", help="markdown rows of the key figures of report files")
    table.add_argument("reports", nargs="+", help="report JSON files (run --json)")
    table.add_argument("--baseline", default=None, help="loopback report the ratio is against")
    return parser


def plan_from_args(args: argparse.Namespace) -> Plan:
    roles = [f"sim{i}" for i in range(args.sims)]
    rate = parse_rate(args.rate) if args.rate else None
    core = parse_rate(args.core_rate) if args.core_rate else None
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="hddpg-netlab-"))
    return Plan(
        config=Path(args.config),
        out=out,
        sims=args.sims,
        sim_shape=Shape(rate, args.loss, args.queue_ms),
        core_shape=Shape(core),
        warmup_s=args.warmup,
        window_s=args.window,
        faults=tuple(parse_fault(f, roles) for f in args.fault),
        partition_mode=args.partition_mode,
        overrides=tuple(args.set),
        loopback=args.loopback,
        shared_memory=args.shm,
        evaluator=not args.no_evaluator,
    )


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def print_summary(report: dict[str, Any]) -> None:
    p = report["plan"]
    print(
        f"{p['sims']} sims, link {p['sim_link']}, faults {p['faults'] or 'none'}, "
        f"window {report['window_s']:.0f} s (ready after {report['ready_s']:.0f} s)"
    )
    print("learner  " + "  ".join(f"{k}={_fmt(v)}" for k, v in report["learner"].items()))
    for name, fig in report["sims"].items():
        print(f"{name:8} " + "  ".join(f"{k}={_fmt(v)}" for k, v in fig.items()))
    for name, fig in report["links"].items():
        print(f"link {name:8} " + "  ".join(f"{k}={_fmt(v)}" for k, v in fig.items()))
    for f in report["faults"]:
        print("fault    " + "  ".join(f"{k}={_fmt(v)}" for k, v in f.items()))
    mem = report["memory"]
    print("rss growth KiB " + "  ".join(f"{n}={m['growth_kib']}" for n, m in mem.items()))
    print("accounting " + "  ".join(f"{k}={_fmt(v)}" for k, v in report["accounting"].items()))


COLUMNS = (
    "run", "link", "sims", "updates/s", "× loopback", "U", "transitions/s", "lag versions "
    "mean / max", "lag s mean / max", "weights delivery s mean / max", "repairs / received",
    "down Mbit/s per sim", "lost packets", "lost batches", "status silence s",
)  # fmt: skip


def markdown_table(paths: list[str], baseline: str | None) -> str:
    """One row per report: the figures docs/NETWORK.md quotes."""
    base = json.loads(Path(baseline).read_text()) if baseline else None
    rows = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for path in paths:
        r = json.loads(Path(path).read_text())
        lrn, sims, links = r["learner"], r["sims"], r["links"]
        ups = lrn["updates_per_s"]
        ratio = ups / base["learner"]["updates_per_s"] if base and ups else None

        def pair(a: Any, b: Any) -> str:
            return f"{_fmt(a)} / {_fmt(b)}"

        def sims_mean(key: str, sims: dict[str, Any] = sims) -> float | None:
            vals = [f[key] for f in sims.values() if f.get(key) is not None]
            return sum(vals) / len(vals) if vals else None

        def sims_max(key: str, sims: dict[str, Any] = sims) -> float | None:
            return max((f[key] for f in sims.values() if f.get(key) is not None), default=None)

        sim_links = [v for k, v in links.items() if k.startswith("sim") and v]
        down = sum(v["down_mbit_s"] for v in sim_links) / len(sim_links) if sim_links else None
        lost_pk = sum(v["down_lost_packets"] + v["up_lost_packets"] for v in sim_links)
        repairs = sum(f.get("weights_repairs") or 0 for f in sims.values())
        received = sum(f.get("weights_received") or 0 for f in sims.values())
        cells = [
            Path(path).stem, r["plan"]["sim_link"], str(r["plan"]["sims"]), _fmt(ups),
            _fmt(ratio), _fmt(lrn["updates_per_insert"]),
            _fmt(sum(f.get("transitions_sent_per_s") or 0 for f in sims.values())),
            pair(lrn["policy_lag_versions_mean"], lrn["policy_lag_versions_max"]),
            pair(lrn["policy_lag_s_mean"], lrn["policy_lag_s_max"]),
            pair(sims_mean("weights_delivery_s_mean"), sims_max("weights_delivery_s_max")),
            f"{repairs:.0f} / {received:.0f}", _fmt(down),
            str(lost_pk) if sim_links else "-", _fmt(r["accounting"]["lost_messages"]),
            _fmt(lrn["status_gap_max_s"]),
        ]  # fmt: skip
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "table":
        try:
            print(markdown_table(args.reports, args.baseline))
        except (OSError, ValueError, KeyError) as e:
            print(f"netlab: {e}", file=sys.stderr)
            return 2
        return 0
    if args.command == "cleanup":
        removed = remove_leftovers()
        print(f"removed {len(removed)} namespaces" + (f": {' '.join(removed)}" if removed else ""))
        return 0

    def interrupted(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, interrupted)
    try:
        plan = plan_from_args(args)
        obs = Lab(plan).run()
    except (ConfigError, LabError, LabRunError) as e:
        print(f"netlab: {e}", file=sys.stderr)
        return 2 if isinstance(e, ConfigError) else 1
    except KeyboardInterrupt:
        print("netlab: interrupted; the lab is torn down", file=sys.stderr)
        return 130
    report = summarise(obs)
    (plan.out / "observations.json").write_text(json.dumps(obs))
    text = json.dumps(report, indent=1)
    (plan.out / "report.json").write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    print_summary(report)
    print(f"logs, tap and report: {plan.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
