"""The figures of one lab run, from what the tap recorded and the lab sampled: the
learner's rates and lag, each simulator's rates and weights, each link's bytes and
drops, memory, and for each fault when every service was back.

All times are the host's monotonic clock (every namespace shares it). A rate is the
change of a counter between the first and the last metrics message inside the window,
over the time between their arrivals.
"""

from __future__ import annotations

import itertools
import statistics
from typing import Any

Row = dict[str, Any]


def _in(rows: list[Row], t0: float, t1: float) -> list[Row]:
    return [r for r in rows if t0 <= r["t"] <= t1]


def _metrics(tap: list[Row], service: str, instance: str) -> list[Row]:
    tail = f"/metrics/{service}/{instance}"
    return [r for r in tap if r["kind"] == "metrics" and r["key"].endswith(tail)]


def _rate(rows: list[Row], counter: str) -> float | None:
    if len(rows) < 2 or rows[-1]["t"] <= rows[0]["t"]:
        return None
    a, b = rows[0]["data"]["counters"], rows[-1]["data"]["counters"]
    if counter not in a or counter not in b:
        return None
    return float(b[counter] - a[counter]) / float(rows[-1]["t"] - rows[0]["t"])


def _delta(rows: list[Row], counter: str) -> float | None:
    if len(rows) < 2:
        return None
    a, b = rows[0]["data"]["counters"], rows[-1]["data"]["counters"]
    return float(b.get(counter, 0) - a.get(counter, 0))


def _gauges(rows: list[Row], name: str) -> list[float]:
    return [float(v) for r in rows if (v := r["data"]["gauges"].get(name)) is not None]


def _mean(values: list[float]) -> float | None:
    return statistics.fmean(values) if values else None


def _last(values: list[float]) -> float | None:
    return values[-1] if values else None


def _max(values: list[float]) -> float | None:
    return max(values) if values else None


def _event_time(events: list[Row], what: str) -> float:
    return float(next(e["t"] for e in events if e["what"] == what))


def status_gap_max(tap: list[Row], t0: float, t1: float) -> float | None:
    """The longest silence of the learner's status (the fleet's credit) at the router."""
    times = [r["t"] for r in tap if r["kind"] == "status" and t0 <= r["t"] <= t1]
    return max((b - a for a, b in itertools.pairwise(times)), default=None)


def learner_figures(tap: list[Row], t0: float, t1: float) -> Row:
    rows = _in(_metrics(tap, "learner", "0"), t0, t1)
    ups, ins = _delta(rows, "updates"), _delta(rows, "transitions_inserted")
    return {
        "updates_per_s": _rate(rows, "updates"),
        "inserts_per_s": _rate(rows, "transitions_inserted"),
        "updates_per_insert": ups / ins if ups is not None and ins else None,
        "achieved_u": _last(_gauges(rows, "achieved_u")),
        "policy_lag_versions_mean": _mean(_gauges(rows, "policy_lag_versions_mean")),
        "policy_lag_versions_max": _max(_gauges(rows, "policy_lag_versions_max")),
        "policy_lag_s_mean": _mean(_gauges(rows, "policy_lag_s_mean")),
        "policy_lag_s_max": _max(_gauges(rows, "policy_lag_s_max")),
        "weights_published": _delta(rows, "weights_published"),
        "lost_messages": _delta(rows, "lost_messages"),
        "rejected_experience": _delta(rows, "rejected_experience"),
        "status_gap_max_s": status_gap_max(tap, t0, t1),
    }


def sim_figures(tap: list[Row], sim: str, t0: float, t1: float) -> Row:
    rows = _in(_metrics(tap, "sim", sim), t0, t1)
    status = [r for r in tap if r["kind"] == "status"]
    lags = []
    for r in rows:  # the learner's newest version when this sim's report arrived
        before = [s for s in status if s["t"] <= r["t"]]
        held = r["data"]["gauges"].get("weights_version")
        if before and held is not None:
            lags.append(float(before[-1]["data"]["weights_version"] - held))
    return {
        "env_steps_per_s": _rate(rows, "env_steps"),
        "transitions_sent_per_s": _rate(rows, "transitions_sent"),
        "version_lag_mean": _mean(lags),
        "version_lag_max": _max(lags),
        "weights_received": _delta(rows, "weights_received"),
        "weights_repairs": _delta(rows, "weights_repairs"),
        "weights_delivery_s_mean": _mean(_gauges(rows, "weights_delivery_s_mean")),
        "weights_delivery_s_max": _max(_gauges(rows, "weights_delivery_s_max")),
        "credit_wait_s": _delta(rows, "credit_wait_s"),
    }


def link_figures(samples: list[Row], role: str) -> Row:
    rows = [s for s in samples if role in s["links"]]
    if len(rows) < 2:
        return {}
    a, b, dt = rows[0]["links"][role], rows[-1]["links"][role], rows[-1]["t"] - rows[0]["t"]
    return {
        "down_mbit_s": (b["down_bytes"] - a["down_bytes"]) * 8 / dt / 1e6,
        "up_mbit_s": (b["up_bytes"] - a["up_bytes"]) * 8 / dt / 1e6,
        "down_lost_packets": b["down_lost"] - a["down_lost"],
        "up_lost_packets": b["up_lost"] - a["up_lost"],
        "down_loss_pct": _pct(
            b["down_lost"] - a["down_lost"], b["down_packets"] - a["down_packets"]
        ),
        "up_loss_pct": _pct(b["up_lost"] - a["up_lost"], b["up_packets"] - a["up_packets"]),
        "shaper_drops": (b["down_shaper_drops"] - a["down_shaper_drops"])
        + (b["up_shaper_drops"] - a["up_shaper_drops"]),
    }


def _pct(lost: int, sent: int) -> float | None:
    return 100.0 * lost / sent if sent > 0 else None


def memory_figures(samples: list[Row]) -> Row:
    out: Row = {}
    for name in samples[0]["rss_kib"] if samples else []:
        values = [s["rss_kib"][name] for s in samples if s["rss_kib"].get(name)]
        if values:
            out[name] = {
                "start_kib": values[0],
                "max_kib": max(values),
                "growth_kib": max(values) - values[0],
            }
    return out


def fault_figures(obs: Row) -> list[Row]:
    """For each healed link: when the simulator's token left and came back, when its
    metrics and its experience flowed again, and the learner's rate meanwhile."""
    tap, events = obs["tap"], obs["events"]
    out = []
    cuts: dict[str, float] = {}
    for e in events:
        if e["what"] not in ("cut", "heal"):
            continue
        for role in e["targets"]:
            if e["what"] == "cut":
                cuts.setdefault(role, e["t"])
                continue
            if role not in cuts or not role.startswith("sim"):
                cuts.pop(role, None)
                continue
            cut_t, heal_t, sim = cuts.pop(role), e["t"], role[3:]
            alive_key = f"/alive/sim/{sim}"
            leave = next(
                (
                    r["t"]
                    for r in tap
                    if r["kind"] == "leave" and r["key"].endswith(alive_key) and cut_t <= r["t"]
                ),
                None,
            )
            join = next(
                (
                    r["t"]
                    for r in tap
                    if r["kind"] == "join" and r["key"].endswith(alive_key) and r["t"] >= heal_t
                ),
                None,
            )
            rows = _metrics(tap, "sim", sim)
            at_heal = [r for r in rows if r["t"] <= heal_t]
            sent_before = (
                at_heal[-1]["data"]["counters"].get("transitions_sent", 0) if at_heal else 0
            )
            after = [r for r in rows if r["t"] > heal_t]
            metrics_back = after[0]["t"] if after else None
            flowing = next(
                (
                    r["t"]
                    for r in after
                    if r["data"]["counters"].get("transitions_sent", 0) > sent_before
                ),
                None,
            )
            learner = _in(_metrics(tap, "learner", "0"), cut_t, heal_t)
            out.append(
                {
                    "fault": e["fault"],
                    "target": role,
                    "cut_s": heal_t - cut_t,
                    "token_left_after_cut_s": None
                    if leave is None or leave > heal_t
                    else leave - cut_t,
                    "token_back_after_heal_s": None if join is None else join - heal_t,
                    "metrics_back_after_heal_s": None
                    if metrics_back is None
                    else metrics_back - heal_t,
                    "experience_back_after_heal_s": None if flowing is None else flowing - heal_t,
                    "learner_updates_per_s_during": _rate(learner, "updates"),
                }
            )
    return out


def accounting(obs: Row, sims: int) -> Row:
    """Batches the simulators sent against what the learner received and counted lost,
    from their final metrics (after the simulators stopped and the learner took all)."""
    tap = obs["tap"]
    sent, incomplete = 0, []
    for i in range(sims):
        rows = _metrics(tap, "sim", str(i))
        if rows:
            sent += int(rows[-1]["data"]["counters"].get("batches_sent", 0))
        else:
            incomplete.append(f"sim{i}")
    learner = _metrics(tap, "learner", "0")
    last = learner[-1]["data"]["counters"] if learner else {}
    received, lost = int(last.get("messages", 0)), int(last.get("lost_messages", 0))
    return {
        "batches_sent": sent,
        "batches_received": received,
        "lost_messages": lost,
        "duplicate_messages": int(last.get("duplicate_messages", 0)),
        "rejected_experience": int(last.get("rejected_experience", 0)),
        "unaccounted": sent - received - lost,
        "sims_without_metrics": incomplete,
    }


def summarise(obs: Row) -> Row:
    plan, events = obs["plan"], obs["events"]
    t0, t1 = _event_time(events, "window_start"), _event_time(events, "window_end")
    tap = obs["tap"]
    sims = [str(i) for i in range(plan["sims"])]
    return {
        "plan": plan,
        "ready_s": obs["ready_s"],
        "window_s": t1 - t0,
        "learner": learner_figures(tap, t0, t1),
        "sims": {f"sim{s}": sim_figures(tap, s, t0, t1) for s in sims},
        "links": {
            role: link_figures(obs["samples"], role)
            for role in (obs["samples"][0]["links"] if obs["samples"] else {})
        },
        "memory": memory_figures(obs["samples"]),
        "faults": fault_figures(obs),
        "accounting": accounting(obs, plan["sims"]),
        "exit_codes": obs["exit_codes"],
    }
