"""``python -m services.evaluator --config FILE [--run ID] [--zenoh-connect ...]`` (also
``hddpg evaluator``): the periodic 10-episode tests of one run (services/README.md)."""

from __future__ import annotations

import argparse

from services.runtime import StopSignal, add_service_arguments, service_context


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hddpg evaluator",
        description="The evaluator: tests the latest weights every N global episodes without "
        "exploration noise, publishes EvalResult, appends eval.jsonl, draws learning curves.",
    )
    add_service_arguments(parser, default_instance="0")
    args = parser.parse_args(argv)
    stop = StopSignal().install()
    ctx = service_context("evaluator", args)
    ctx.folder.create(ctx.experiment.source)

    from services.evaluator.service import EvaluatorService

    return EvaluatorService(ctx, stop).run()


if __name__ == "__main__":
    from hddpg.cli import run_entry

    raise SystemExit(run_entry(main))
