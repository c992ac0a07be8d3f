"""The one format every benchmark writes: ``bench/results/NAME.json`` with its
``figures``, ``ratios`` (against a baseline run side by side) and ``machine``."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).with_name("results")


def write_result(
    name: str,
    figures: Mapping[str, Any],
    ratios: Mapping[str, Any],
    machine: str,
    *,
    quick: bool = False,
    **extra: Any,
) -> Path:
    """Write ``results/<name>.json`` (``machine`` marked when it was a quick run); say so."""
    path = RESULTS / f"{name}.json"
    result = {
        "figures": dict(figures),
        "ratios": dict(ratios),
        "machine": machine + (" (quick run)" if quick else ""),
        **extra,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}")
    return path
