"""Reading network health (``agents/common/health.py`` measures it): warnings and one
compact line, without torch — ``hddpg up`` and ``hddpg watch`` show them from the
learner's ``health.*`` metrics gauges."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

DEAD_BELOW = 0.05
"""A layer with fewer than this fraction of its units alive is reported dead."""
BLIND_BELOW = 1e-3
"""A critic whose advantage spread across probe states is below this is reported blind."""


def blindness_figures(keys: Iterable[str]) -> list[str]:
    """Per critic, in the keys' order, the figure that says it is blind when below
    ``BLIND_BELOW``: its advantage spread where it chooses between columns (h-DDPG's meta
    critic, DQN's Q), else its Q spread (per-task heads: multi-DDPG's and DDPG's critic)."""
    keys = list(dict.fromkeys(keys))
    present = set(keys)
    out = []
    for key in keys:
        critic, _, figure = key.rpartition(".")
        choosing = f"{critic}.advantage_spread" in present
        if figure == ("advantage_spread" if choosing else "q_spread"):
            out.append(key)
    return out


def warnings(health: Mapping[str, float]) -> list[str]:
    """Readable warnings from a flat health dict: dead layers, blind critics (by
    ``blindness_figures``)."""
    blind = set(blindness_figures(health))
    out = []
    for key, value in health.items():
        if key.startswith("alive.") and value < DEAD_BELOW:
            out.append(f"{key[6:]} dead ({value:.0%} of units alive)")
        elif key in blind and value < BLIND_BELOW:
            out.append(f"{key.rpartition('.')[0]} blind (Q varies {value:.1e} across states)")
    return out


def summary(values: Mapping[str, float], prefix: str = "") -> str | None:
    """One compact line: alive fraction per layer, the spread and greedy choices of the Q
    that chooses (h-DDPG's meta critic, DQN's; else the critic's Q spread), the actors'
    outputs at the bound (``prefix``: how the keys start, e.g. ``"health."`` in metrics
    gauges); None if empty."""
    alive = {k[len(prefix) + 6 :]: v for k, v in values.items() if k.startswith(f"{prefix}alive.")}
    if not alive:
        return None
    parts = [" ".join(f"{name} {v:.0%}" for name, v in alive.items())]
    chooser = next((c for c in ("meta_q", "q") if f"{prefix}{c}.advantage_spread" in values), None)
    if chooser is not None:  # h-DDPG's meta critic, DQN's Q over the fixed skills
        q = f"{prefix}{chooser}."
        choices = [v for k, v in values.items() if k.startswith(f"{q}choice_")]
        parts.append(
            f"{chooser} spread {values.get(f'{q}q_spread', 0.0):.3g} "
            f"adv {values[f'{q}advantage_spread']:.3g} "
            f"choices {'/'.join(f'{c:.0%}' for c in choices)}"
        )
    elif (critic := values.get(f"{prefix}critic_q.q_spread")) is not None:
        parts.append(f"critic_q spread {critic:.3g}")
    saturated = [v for k, v in values.items() if k.startswith(prefix) and k.endswith(".saturated")]
    if saturated:
        parts.append(f"actors at bound {'/'.join(f'{v:.0%}' for v in saturated)}")
    return "alive: " + " | ".join(parts)


def lines(gauges: Mapping[str, float], prefix: str = "health.") -> list[str]:
    """What a live view shows of the learner's health gauges: one line, and a WARNING line
    naming dead layers and blind critics; [] before the first measurement."""
    line = summary(gauges, prefix)
    if line is None:
        return []
    found = warnings({k[len(prefix) :]: v for k, v in gauges.items() if k.startswith(prefix)})
    return [f"health {line}", *([f"WARNING: {'; '.join(found)}"] if found else [])]
