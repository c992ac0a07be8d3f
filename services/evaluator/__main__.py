"""``python -m services.evaluator --config FILE [--run ID] [--zenoh-connect ...]`` (also
``hddpg evaluator``): the periodic 10-episode tests of one run (services/README.md)."""

from __future__ import annotations

from hddpg.entry import run_entry
from services.runtime import Service, ServiceContext, StopSignal, service_main


def build(ctx: ServiceContext, stop: StopSignal) -> Service:
    from services.evaluator.service import EvaluatorService  # torch, pybullet: when it runs

    return EvaluatorService(ctx, stop)


def main(argv: list[str] | None = None) -> int:
    return service_main(
        "evaluator",
        "The evaluator: tests the latest weights every N global episodes without exploration "
        "noise, publishes EvalResult, appends eval.jsonl, draws learning curves.",
        argv,
        build,
        lock_role="evaluator",
    )


if __name__ == "__main__":
    raise SystemExit(run_entry(main))
