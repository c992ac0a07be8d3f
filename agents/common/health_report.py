"""Reading network health (``agents/common/health.py`` measures it): warnings and one
compact line, without torch — ``hddpg up`` and ``hddpg watch`` show them from the
learner's ``health.*`` metrics gauges."""

from __future__ import annotations

from collections.abc import Mapping

DEAD_BELOW = 0.05
"""A layer with fewer than this fraction of its units alive is reported dead."""
BLIND_BELOW = 1e-3
"""A critic whose advantage spread across probe states is below this is reported blind."""


def warnings(health: Mapping[str, float]) -> list[str]:
    """Readable warnings from a flat health dict: dead layers, blind critics."""
    out = []
    for key, value in health.items():
        if key.startswith("alive.") and value < DEAD_BELOW:
            out.append(f"{key[6:]} dead ({value:.0%} of units alive)")
        elif key.endswith(".advantage_spread") and value < BLIND_BELOW:
            critic = key.removesuffix(".advantage_spread")
            out.append(f"{critic} blind (Q varies {value:.1e} across states)")
    return out


def summary(values: Mapping[str, float], prefix: str = "") -> str | None:
    """One compact line: alive fraction per layer, the meta Q's spread and greedy choices
    (``prefix``: how the keys start, e.g. ``"health."`` in metrics gauges); None if empty."""
    alive = {k[len(prefix) + 6 :]: v for k, v in values.items() if k.startswith(f"{prefix}alive.")}
    if not alive:
        return None
    parts = [" ".join(f"{name} {v:.0%}" for name, v in alive.items())]
    for critic in ("meta_q", "q"):
        spread = values.get(f"{prefix}{critic}.advantage_spread")
        if spread is None:
            continue
        choices = [
            values[f"{prefix}{critic}.choice_{g}"]
            for g in range(64)
            if f"{prefix}{critic}.choice_{g}" in values
        ]
        parts.append(
            f"{critic} spread {values.get(f'{prefix}{critic}.q_spread', 0.0):.3g} "
            f"adv {spread:.3g} choices {'/'.join(f'{c:.0%}' for c in choices)}"
        )
        break
    return "alive: " + " | ".join(parts)


def prefixed_warnings(values: Mapping[str, float], prefix: str) -> list[str]:
    """``warnings`` of the keys that start with ``prefix`` (metrics gauges ``health.*``)."""
    return warnings({k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)})
