"""Where a live run's CPU goes: each service process's share of one core, and each of its
threads', over a window — read from /proc, so it costs the run nothing.

    .venv/bin/python bench/cpu_shares.py --run RUN            # 60-s window
    .venv/bin/python bench/cpu_shares.py --run RUN --quick    # 10-s window

RUN is the ``--run`` of a live ``hddpg up`` (the processes whose command line names it).
Writes bench/results/cpu_shares.json. The shares add up to at most the core count; what
the machine's other work took is ``machine busy`` minus their sum.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from results_file import write_result

from hddpg.machine import describe_machine

TICK = os.sysconf("SC_CLK_TCK")


def _ticks(stat: Path) -> int:
    """utime + stime of a /proc stat file (fields 14 and 15, after the comm's ')')."""
    fields = stat.read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def run_processes(run: str) -> dict[int, str]:
    """pid → service name (``services.learner`` …) of the processes of ``run``."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if "--run" in words and words[words.index("--run") + 1 : words.index("--run") + 2] == [run]:
            module = words[words.index("-m") + 1] if "-m" in words else Path(words[0]).name
            found[int(entry.name)] = module.removeprefix("services.")
    return found


def sample(pids: dict[int, str]) -> dict[str, int]:
    """Ticks so far of every process and thread (``name`` and ``name · comm tid``)."""
    out: dict[str, int] = {}
    seen: dict[str, int] = {}
    for pid, name in sorted(pids.items()):
        seen[name] = seen.get(name, -1) + 1
        label = f"{name}/{seen[name]}" if name in ("sim",) else name
        try:
            out[label] = _ticks(Path(f"/proc/{pid}/stat"))
            for task in Path(f"/proc/{pid}/task").iterdir():
                comm = (task / "comm").read_text().strip()
                out[f"{label} · {comm} {task.name}"] = _ticks(task / "stat")
        except OSError:
            continue
    return out


def machine_busy() -> tuple[int, int]:
    """(busy, total) jiffies of all cores from /proc/stat."""
    cpu = [int(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    idle = cpu[3] + cpu[4]
    return sum(cpu) - idle, sum(cpu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="the live run's id")
    parser.add_argument("--window-s", type=float, default=60.0)
    parser.add_argument("--quick", action="store_true", help="a 10-s window")
    args = parser.parse_args(argv)
    window = 10.0 if args.quick else args.window_s
    pids = run_processes(args.run)
    if not pids:
        parser.error(f"--run: no live process of run {args.run!r}")

    from rich.console import Console
    from rich.table import Table

    before, busy0, t0 = sample(pids), machine_busy(), time.monotonic()
    time.sleep(window)
    after, busy1, wall = sample(pids), machine_busy(), time.monotonic() - t0
    share = {k: (after[k] - before.get(k, 0)) / TICK / wall for k in after}
    cores = os.cpu_count() or 1
    busy = cores * (busy1[0] - busy0[0]) / max(1, busy1[1] - busy0[1])

    table = Table(title=f"CPU of run {args.run} over {wall:.0f} s (1.00 = one core)")
    table.add_column("process · thread")
    table.add_column("share", justify="right")
    for k, v in sorted(share.items()):
        if "·" not in k or v >= 0.01:
            table.add_row(k if "·" not in k else f"  {k}", f"{v:.2f}")
    table.add_row("machine busy (all processes)", f"{busy:.2f} of {cores}")
    Console().print(table)
    processes = {k: v for k, v in share.items() if "·" not in k}
    figures = {
        **{f"{k}.core_share": round(v, 3) for k, v in share.items() if v >= 0.005},
        "machine.busy_cores": round(busy, 3),
        "window_s": round(wall, 1),
    }
    ratios = {"run_over_machine_busy": round(sum(processes.values()) / max(busy, 1e-9), 3)}
    write_result("cpu_shares", figures, ratios, describe_machine(), quick=args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
