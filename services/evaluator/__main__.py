"""``python -m services.evaluator --config FILE [--run ID] [--zenoh-connect ...]`` (also
``hddpg evaluator``): the periodic 10-episode tests of one run (services/README.md)."""

from __future__ import annotations

from services.runtime import service_main


def main(argv: list[str] | None = None) -> int:
    def build(ctx, stop):
        from services.evaluator.service import EvaluatorService

        return EvaluatorService(ctx, stop)

    return service_main(
        "evaluator",
        "The evaluator: tests the latest weights every N global episodes without exploration "
        "noise, publishes EvalResult, appends eval.jsonl, draws learning curves.",
        argv,
        build,
    )


if __name__ == "__main__":
    from hddpg.cli import run_entry

    raise SystemExit(run_entry(main))
