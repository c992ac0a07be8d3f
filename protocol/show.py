"""``hddpg protocol show``: print every message on a key expression, decoded, one per line.

The way a person looks at a running system from outside::

    hddpg protocol show --run exp1            # a client of tcp/127.0.0.1:7447 by default
    hddpg protocol show 'hddpg/v1/exp1/metrics/**' --count 5

``--run RUN`` is refused (one line, exit code 2) when no process of that run holds a
liveliness token on the router: a mistyped run id would otherwise print nothing, for
ever. A key expression is subscribed to as it is, so ``'hddpg/v1/RUN/**'`` waits for
a run that has not started yet.

Bulk messages are summarised (sequence numbers, counts, versions); JSON messages are
printed whole. A message that does not decode prints ``INVALID`` and the reason.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from datetime import datetime

import numpy as np

from hddpg.errors import ConfigError
from protocol import codec
from protocol.errors import ProtocolError
from protocol.keys import Keys, check_key_expr, parse_key
from protocol.limits import DEFAULT_LIMITS
from protocol.messages import ExperienceBatch, Message, Weights
from protocol.session import (
    SessionConfig,
    add_session_arguments,
    open_session,
    or_local_router,
    session_config_from_args,
)
from protocol.streams import live_tokens
from protocol.tap import Tap, TapItem, check_count_and_duration


def summarize(msg: Message) -> str:
    """One line describing ``msg``: what a person needs to see at a glance."""
    if isinstance(msg, ExperienceBatch):
        n = len(msg)
        parts = [f"sim={msg.sim}", f"seq={msg.seq}", f"n={n}", f"frames={len(msg.frame_ids)}",
                 f"k={msg.frame_stack}"]  # fmt: skip
        if n:
            ends = int((msg.terminated | msg.truncated).sum())
            events = Counter(e for e in msg.event if e is not None)
            parts += [
                f"episodes={int(msg.episode.min())}..{int(msg.episode.max())}",
                f"ends={ends}",
                f"weights_version={int(msg.weights_version.min())}..{int(msg.weights_version.max())}",
                f"meta_reward_sum={float(msg.meta_reward.sum()):.3g}",
                f"rewards_mean={np.round(msg.rewards.mean(axis=0), 3).tolist()}",
            ]
            if events:
                parts.append("events=" + ",".join(f"{e}:{c}" for e, c in sorted(events.items())))
        return " ".join(parts)
    if isinstance(msg, Weights):
        age = f" age_s={time.time() - msg.time_s:.3f}" if msg.time_s is not None else ""
        return (
            f"version={msg.version} update_count={msg.update_count} arrays={len(msg.arrays)} "
            f"params={msg.n_params:,} crc32=0x{msg.checksum:08x}{age}"
        )
    return json.dumps(codec.to_json_object(msg), separators=(",", ":"))[:2000]


def describe_item(item: TapItem) -> str:
    """The printed line for one received sample."""
    stamp = datetime.fromtimestamp(item.received_s).strftime("%H:%M:%S.%f")[:-3]
    try:
        short = "/".join(str(item.key).split("/")[3:]) or item.key
        parse_key(item.key)
    except ProtocolError:
        short = item.key
    if item.liveliness:
        return f"{stamp} {short} {item.kind.upper()}"
    if item.kind != "put":
        return f"{stamp} {short} {item.kind.upper()}"
    try:
        msg = codec.decode_any(item.payload, item.encoding, DEFAULT_LIMITS)
    except ProtocolError as e:
        return f"{stamp} {short} INVALID ({len(item.payload)} bytes, {item.encoding}): {e}"
    return f"{stamp} {short} {type(msg).__name__} {summarize(msg)}"


def no_live_run(tool: str, keys: Keys, cfg: SessionConfig) -> str:
    """The one line for a run no live process of which holds a liveliness token."""
    where = ", ".join(cfg.connect) or cfg.config_file or "this session"
    return (
        f"{tool}: no run {keys.run_id!r} is live on {where} (no liveliness token under "
        f"{keys.all_alive}); to wait for it to start: hddpg protocol show "
        f"'{keys.everything}'"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hddpg protocol show",
        description="Subscribe to a key expression and print each decoded message on one line.",
    )
    parser.add_argument(
        "key_expr", nargs="?", default=None, help="Zenoh key expression (default: all of --run)"
    )
    parser.add_argument(
        "--run", default=None,
        help="run id: show hddpg/v1/RUN/** and liveliness (refused when no process of the run "
        "is alive; a KEY_EXPR waits for anything)",
    )  # fmt: skip
    parser.add_argument("--count", type=int, default=None, help="stop after N messages")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    add_session_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.key_expr is None and args.run is None:
        raise ConfigError("protocol show: give a KEY_EXPR or --run RUN")
    check_count_and_duration(args.count, args.duration)
    keys = Keys(args.run) if args.run else None
    key_expr = check_key_expr(args.key_expr) if args.key_expr else Keys(args.run).everything
    cfg = or_local_router(session_config_from_args(args))
    session = open_session(cfg)
    seen = 0
    deadline = time.monotonic() + args.duration if args.duration else None
    try:
        if keys is not None and args.key_expr is None and not live_tokens(session, keys):
            raise ConfigError(no_live_run("protocol show", keys, cfg))
        with Tap(session, key_expr, alive_expr=keys.all_alive if keys else None) as tap:
            while args.count is None or seen < args.count:
                left = 0.5 if deadline is None else min(0.5, deadline - time.monotonic())
                if deadline is not None and left <= 0:
                    break
                item = tap.get(left)
                if item is None:
                    continue
                print(describe_item(item), flush=True)
                seen += 1
            if tap.dropped:
                print(f"(dropped {tap.dropped} samples: printing could not keep up)")
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    from hddpg.entry import run_entry

    raise SystemExit(run_entry(main))
