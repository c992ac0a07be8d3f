"""``hddpg``: the one command-line front door.

Each subcommand lives in the module that owns the concept and exposes
``main(argv: list[str] | None) -> int``; this file only maps names to modules and is
imported lazily, so ``hddpg --help`` stays instant and a service's heavy imports
(torch, pybullet) load only when that service runs. Errors the project raises on
purpose (``HddpgError``: bad config, bad argument, protocol violation) end as one
readable line and exit code 2, never a traceback.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence

from hddpg.errors import HddpgError

# "name" or "group name" -> (module with main(argv), one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "protocol show": ("protocol.show", "subscribe to a key expression and print decoded messages"),
    "protocol check": (
        "protocol.check",
        "validate everything seen on a run's keys against the schema",
    ),
    "protocol router": ("protocol.router", "run a Zenoh router for hddpg services"),
    "router": ("protocol.router", "run a Zenoh router for hddpg services (= protocol router)"),
    "sim show": (
        "services.sim.show",
        "write top-down trajectory and camera pictures of a scenario",
    ),
    "eval": (
        "services.evaluator.heldout",
        "held-out test of a run's saved policy: success with a Wilson 95 % interval",
    ),
    "report": (
        "services.evaluator.report",
        "Table 5-2 and its figures, rebuilt from the committed results",
    ),
    "play": (
        "services.evaluator.play",
        "film a run's saved policy: MP4 of top view and camera, trajectories",
    ),
    "params": ("agents.params", "print the parameter-count table against the thesis's figures"),
    "runs": (
        "services.overview",
        "runs at a glance: status, episodes, best test, checkpoint, age",
    ),
    "board": (
        "services.board",
        "TensorBoard (this machine only) on the runs folder or on some runs",
    ),
    "up": ("services.up", "run an experiment: router, learner, simulators, evaluator, live view"),
    "watch": ("services.watch", "print a run's metrics and evaluation results as they arrive"),
    "learner": ("services.learner.__main__", "start the learner service of a run"),
    "sim": ("services.sim.__main__", "start one simulator of a run"),
    "evaluator": ("services.evaluator.__main__", "start the evaluator service of a run"),
}


def run_entry(main: Callable[[list[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """Run a subcommand's ``main``, turning project errors into one line on stderr."""
    try:
        return int(main(list(argv) if argv is not None else None) or 0)
    except HddpgError as e:
        print(f"hddpg: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _usage(group: str | None = None) -> str:
    """Every command, or with ``group`` (``protocol``) the commands of that group."""
    names = sorted(k for k in COMMANDS if group is None or k.startswith(f"{group} "))
    width = max(len(k) for k in names)
    head = f"hddpg {group} COMMAND" if group else "hddpg COMMAND"
    lines = [f"usage: {head} [ARGS...]   (hddpg COMMAND --help for its options)", ""]
    lines += [f"  {name:<{width}}  {COMMANDS[name][1]}" for name in names]
    return "\n".join(lines)


def _group(word: str) -> str | None:
    """``word`` if it is the first word of two-word commands and no command itself."""
    grouped = any(k.startswith(f"{word} ") for k in COMMANDS)
    return word if grouped and word not in COMMANDS else None


def _version() -> str:
    from hddpg import __version__

    return __version__


def resolve(argv: Sequence[str]) -> tuple[str, list[str]]:
    """Split argv into (command name, rest), matching two-word commands first."""
    if len(argv) >= 2 and f"{argv[0]} {argv[1]}" in COMMANDS:
        return f"{argv[0]} {argv[1]}", list(argv[2:])
    if argv and argv[0] in COMMANDS:
        return argv[0], list(argv[1:])
    raise KeyError(" ".join(argv[:2]))


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"hddpg {_version()}")
        return 0
    try:
        name, rest = resolve(argv)
    except KeyError:
        group = _group(argv[0])
        if group is not None and argv[1:2] in ([], ["-h"], ["--help"]):
            print(_usage(group))  # `hddpg protocol`: its commands
            return 0
        print(
            f"hddpg: error: unknown command {' '.join(argv[:2])!r}\n\n{_usage(group)}",
            file=sys.stderr,
        )
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    sys.argv[0] = f"hddpg {name}"
    return run_entry(module.main, rest)


if __name__ == "__main__":
    raise SystemExit(main())
