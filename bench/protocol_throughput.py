"""Wire-protocol speed: codec cost, bytes on the wire, end-to-end rate, weights latency.

Measured side by side in one run:

1. encode + decode µs per transition for a batch of 32 transitions at k = 4, G = 4,
   64×64 frames (and the reassembly into stacked images, separately);
2. bytes per transition with frame references against a naive message that carries the
   2·k stacked frames of s_t and s_t+1 in every transition (target ≤ 25 % at k = 4);
3. transitions/s from 1, 2 and 4 publishing processes (spawned) into one subscribing
   process over loopback through a router, every message decoded and its sequence number
   checked (zero lost), against raw Zenoh puts of the same bytes with no codec on either
   side, in alternating order (target: our time per transition ≤ 1.5× raw);
4. weights publish → receive latency (decoded, checksum verified) for an h-DDPG-sized
   network (``--weights-params``, default 2 M float32), against raw puts of the bytes.

    .venv/bin/python bench/protocol_throughput.py            # ~2 minutes
    .venv/bin/python bench/protocol_throughput.py --quick    # < 1 minute

Writes bench/results/protocol_throughput.json. Other work on the same cores makes the
absolute numbers noisy; the ratios, measured side by side, are the figures to read.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

import msgpack
import numpy as np
from rich.console import Console
from rich.table import Table

from hddpg.machine import describe_machine
from protocol.codec import array_to_wire, decode, encode
from protocol.keys import Keys
from protocol.messages import ExperienceBatch, Weights
from protocol.reassembly import Reassembler
from protocol.recorder import ExperienceRecorder
from protocol.router import router_process
from protocol.session import SessionConfig, loopback_client_config, open_session
from protocol.streams import declare_publisher, has_subscribers

RESULTS = Path(__file__).with_name("results") / "protocol_throughput.json"
K, G, BATCH, FRAME = 4, 4, 32, (64, 64)


def machine() -> str:
    return describe_machine(("eclipse-zenoh", "msgpack", "numpy", "torch", "pybullet"))


# ---------------------------------------------------------------- realistic batches


def make_batches(
    count: int, sim: str = "sim-0", seed: int = 0, batch: int = BATCH
) -> list[ExperienceBatch]:
    """Batches of `batch` steady-state transitions (episodes of 200 steps), as a sim sends them."""
    rng = np.random.default_rng(seed)
    rec = ExperienceRecorder(sim, K)
    frames = rng.integers(0, 256, (64, *FRAME), dtype=np.uint8)  # reused pixels: cheap to make
    t = 0

    def obs():
        nonlocal t
        t += 1
        return {"image": frames[(t + np.arange(K)) % 64], "sensors": rng.random(6)}

    rec.begin_episode(obs())
    out = []
    while len(out) < count:
        end = rec.step == 199
        rec.record(obs(), action=rng.uniform(-5, 5, 2), actor=int(rng.integers(G)),
                   rewards=rng.integers(0, 2, G), meta_reward=-0.01, terminated=end,
                   truncated=False, event="crash" if end else None, weights_version=3)  # fmt: skip
        if end:
            rec.begin_episode(obs())
        if rec.pending == batch:
            out.append(rec.take())
    return out


def naive_bytes(batch: ExperienceBatch, reasm: Reassembler) -> bytes:
    """The same transitions with both 4-frame stacks inline in every message (no ids)."""
    tr = reasm.ingest(batch)
    obj = {"schema": "naive", "sim": batch.sim, "seq": batch.seq}
    names = ["image", "next_image", "sensors", "next_sensors", "action", "actor", "rewards"]
    names += ["meta_reward", "terminated", "truncated", "episode", "step", "weights_version"]
    for name in names:
        obj[name] = array_to_wire(getattr(tr, name))
    obj["event"] = list(tr.event)
    return msgpack.packb(obj, use_bin_type=True)


def time_per_call(fn, repeats: int) -> float:
    """Median seconds per call over `repeats` timed blocks of 20 calls."""
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(20):
            fn()
        samples.append((time.perf_counter() - t0) / 20)
    return statistics.median(samples)


def codec_figures(repeats: int) -> dict[str, float]:
    batches = make_batches(40)
    batch = batches[3]  # steady state: one new frame per transition
    data = encode(batch)
    encode_s = time_per_call(lambda: encode(batch), repeats)
    decode_s = time_per_call(lambda: decode(ExperienceBatch, data), repeats)
    decoded = [decode(ExperienceBatch, encode(b)) for b in batches]
    reasm, reassemble = Reassembler(512), []  # a store smaller than the stream: it wraps
    for r in range(repeats + 1):  # each pass as a new incarnation, so nothing is a repeat
        passed = [
            ExperienceBatch.from_checked_arrays({**vars(b), "incarnation": r}) for b in decoded
        ]
        t0 = time.perf_counter()
        for b in passed:
            reasm.ingest(b)
        if r:  # the first pass touches the store's pages for the first time
            reassemble.append((time.perf_counter() - t0) / len(decoded))
    reasm = Reassembler(10_000)
    for b in batches[:3]:
        reasm.ingest(b)
    naive = naive_bytes(batch, reasm)
    return {
        "encode_us_per_transition": encode_s / BATCH * 1e6,
        "decode_us_per_transition": decode_s / BATCH * 1e6,
        "encode_decode_us_per_transition": (encode_s + decode_s) / BATCH * 1e6,
        "reassemble_us_per_transition": statistics.median(reassemble) / BATCH * 1e6,
        "bytes_per_transition": len(data) / BATCH,
        "naive_bytes_per_transition": len(naive) / BATCH,
    }


# ---------------------------------------------------------------- end to end


@dataclass(frozen=True)
class Job:
    """What a spawned process needs: where the router is, and what to send."""

    endpoint: str
    config_file: str | None  # a Zenoh JSON5 file for every session (e.g. shared memory off)
    run: str
    raw: bool  # raw puts of ready bytes (the baseline) instead of encoding each batch
    messages: int = 0
    batch: int = BATCH

    def session(self) -> SessionConfig:
        return replace(loopback_client_config(self.endpoint), config_file=self.config_file)


def publisher(job: Job, index: int, ready, go, cpu) -> None:
    """One simulator process: encode (or reuse raw bytes) and put `job.messages` batches."""
    with open_session(job.session()) as session:
        pub = declare_publisher(session, "experience", Keys(job.run).experience(f"sim-{index}"))
        while not has_subscribers(pub):
            time.sleep(0.002)
        batches = make_batches(8, f"sim-{index}", seed=index, batch=job.batch)
        raw_bytes = encode(batches[0])
        ready.release()
        go.wait()
        cpu0 = time.process_time()
        for i in range(job.messages):
            if job.raw:
                pub.put(raw_bytes)
            else:
                b = batches[i % len(batches)]
                object.__setattr__(b, "seq", i)  # the next batch of this simulator
                pub.put(encode(b))
        cpu.put(time.process_time() - cpu0)  # this process's CPU seconds (all its threads)
        time.sleep(0.2)  # let the last puts leave before the session closes


@dataclass(frozen=True)
class EndToEnd:
    """One end-to-end run: rate, CPU per transition (publishers, subscriber, both), loss."""

    transitions_per_s: float
    cpu_us: float  # publishers' and subscriber's, all threads, excluding the router
    publisher_cpu_us: float
    subscriber_cpu_us: float
    lost: int


def end_to_end(job: Job, publishers: int, deadline_s: float = 300.0) -> EndToEnd:
    """Every batch put by ``publishers`` processes, received (and decoded) by this one.

    The CPU time excludes the router (which forwards the same bytes in both modes); it
    is what load on the same cores disturbs least, so its ratio is the steadier one on
    a shared machine. A run that has not received every batch within ``deadline_s``
    (a lost message would leave ``recv`` waiting forever) ends the benchmark.
    """
    import zenoh

    ctx = mp.get_context("spawn")
    ready, go, cpu = ctx.Semaphore(0), ctx.Event(), ctx.Queue()
    with open_session(job.session()) as session:
        sub = session.declare_subscriber(
            Keys(job.run).all_experience, zenoh.handlers.FifoChannel(64)
        )
        procs = [
            ctx.Process(target=publisher, args=(job, i, ready, go, cpu)) for i in range(publishers)
        ]
        for p in procs:
            p.start()
        for _ in procs:
            if not ready.acquire(timeout=120):
                raise SystemExit("a publisher did not start")
        total = publishers * job.messages
        next_seq: dict[str, int] = {}
        lost = received = 0
        watchdog = threading.Timer(deadline_s, _give_up, (job, received, total))
        watchdog.daemon = True
        watchdog.start()
        t0, cpu0 = time.perf_counter(), time.process_time()
        go.set()
        while received < total:
            payload = sub.recv().payload.to_bytes()
            received += 1
            if not job.raw:  # what the learner does: decode, check, count gaps
                got = decode(ExperienceBatch, payload)
                lost += got.seq - next_seq.get(got.sim, 0)
                next_seq[got.sim] = got.seq + 1
        elapsed, sub_cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
        watchdog.cancel()
        pub_cpu_s = sum(cpu.get(timeout=60) for _ in procs)
        for p in procs:
            p.join(timeout=30)
    per = 1e6 / (total * job.batch)
    return EndToEnd(total * job.batch / elapsed, (pub_cpu_s + sub_cpu_s) * per, pub_cpu_s * per,
                    sub_cpu_s * per, lost)  # fmt: skip


def summarise(runs: list[EndToEnd], prefix: str, publishers: int) -> dict[str, float]:
    """The medians of a set of runs as named figures (``prefix`` "raw_" for the baseline)."""
    names = {
        "transitions_per_s": "transitions_per_s",
        "cpu_us": "cpu_us_per_transition",
        "publisher_cpu_us": "publisher_cpu_us_per_transition",
        "subscriber_cpu_us": "subscriber_cpu_us_per_transition",
    }
    return {
        f"{prefix}{figure}_{publishers}_pub": statistics.median(getattr(e, field) for e in runs)
        for field, figure in names.items()
    }


def _give_up(job: Job, received: int, total: int) -> None:
    print(f"end to end ({job.run}): not every batch arrived in time; giving up", flush=True)
    os._exit(1)


# ---------------------------------------------------------------- weights latency


def weights_subscriber(job: Job, results, ready) -> None:
    """A simulator's side: receive, decode and verify each Weights, report its age."""
    import zenoh

    with open_session(job.session()) as session:
        sub = session.declare_subscriber(Keys(job.run).weights, zenoh.handlers.FifoChannel(4))
        ready.release()
        for _ in range(job.messages):
            sample = sub.recv()
            payload = sample.payload.to_bytes()
            if job.raw:
                sent = float(sample.attachment.to_bytes().decode())
            else:
                sent = decode(Weights, payload).time_s  # decode + checksum verification
            results.put(time.time() - sent)


def weights_latency(job: Job, params: int) -> float:
    """Median seconds from the learner's put to a decoded, verified Weights in a simulator."""
    ctx = mp.get_context("spawn")
    results, ready = ctx.Queue(), ctx.Semaphore(0)
    rng = np.random.default_rng(0)
    sizes = [params // 2, params // 4, params // 8]
    sizes.append(params - sum(sizes))
    arrays = {
        f"layer{i}.weight": rng.standard_normal(n, dtype=np.float32) for i, n in enumerate(sizes)
    }
    proc = ctx.Process(target=weights_subscriber, args=(job, results, ready))
    proc.start()
    if not ready.acquire(timeout=120):
        raise SystemExit("the weights subscriber did not start")
    latencies = []
    with open_session(job.session()) as session:
        pub = declare_publisher(session, "weights", Keys(job.run).weights)
        while not has_subscribers(pub):
            time.sleep(0.002)
        raw_bytes = encode(Weights(1, 0, arrays, time_s=time.time()))
        for version in range(1, job.messages + 1):
            if job.raw:
                pub.put(raw_bytes, attachment=repr(time.time()))
            else:  # what the learner does: build (checksum), check, encode, put
                pub.put(encode(Weights(version, version * 100, arrays, time_s=time.time())))
            latencies.append(results.get(timeout=60))  # one in flight: latency, not throughput
    proc.join(timeout=30)
    return statistics.median(latencies)


# ---------------------------------------------------------------- main


def report(console: Console, figures: dict, ratios: dict, title: str, params: int) -> None:
    table = Table(title=title)
    for col in ("figure", "ours", "baseline", "ratio", "target"):
        table.add_column(col, justify="left" if col == "figure" else "right")
    f, r = figures, ratios
    rows = [
        ("encode + decode µs / transition", f"{f['encode_decode_us_per_transition']:.2f}"),
        ("reassembly µs / transition", f"{f['reassemble_us_per_transition']:.2f}"),
        ("bytes / transition, k=4 (vs 2·k frames inline)", f"{f['bytes_per_transition']:.0f}",
         f"{f['naive_bytes_per_transition']:.0f}", f"{r['bytes_vs_naive_k4']:.3f}", "≤ 0.25"),
    ]  # fmt: skip
    for n in (1, 2, 4):
        rows.append((f"transitions/s, {n} publisher(s) (vs raw puts)",
                     f"{f[f'transitions_per_s_{n}_pub']:,.0f}",
                     f"{f[f'raw_transitions_per_s_{n}_pub']:,.0f}",
                     f"{r[f'time_vs_raw_{n}_pub']:.2f}×", "≤ 1.5×"))  # fmt: skip
        rows.append((f"  CPU µs / transition, {n} publisher(s) (vs raw)",
                     f"{f[f'cpu_us_per_transition_{n}_pub']:.1f}",
                     f"{f[f'raw_cpu_us_per_transition_{n}_pub']:.1f}",
                     f"{r[f'cpu_vs_raw_{n}_pub']:.2f}×", ""))  # fmt: skip
        for side in ("publisher", "subscriber"):
            ours, raw = (f[f"{p}{side}_cpu_us_per_transition_{n}_pub"] for p in ("", "raw_"))
            rows.append(
                (f"    of which {side}s", f"{ours:.1f}", f"{raw:.1f}", f"{ours / raw:.2f}×")
            )
    rows.append((f"weights latency ms, {params / 1e6:g} M params (vs raw put)",
                 f"{f['weights_latency_ms']:.1f}", f"{f['raw_weights_latency_ms']:.1f}",
                 f"{r['weights_latency_vs_raw']:.2f}×", ""))  # fmt: skip
    for row in rows:
        table.add_row(*row, *[""] * (5 - len(row)))
    console.print(table)
    console.print("no batch lost in any end-to-end run (sequence numbers checked)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="finish in under a minute")
    parser.add_argument("--weights-params", type=int, default=2_000_000, help="(2 000 000)")
    parser.add_argument("--batch", type=int, default=BATCH, help="transitions per message (32)")
    parser.add_argument(
        "--no-shm", action="store_true", help="disable Zenoh's shared memory (TCP, as across hosts)"
    )
    args = parser.parse_args(argv)
    console = Console()
    repeats, messages, weight_msgs, rounds = (5, 150, 5, 1) if args.quick else (15, 600, 15, 2)
    figures: dict[str, float] = {}
    ratios: dict[str, float] = {}

    console.print("codec ...")
    figures.update(codec_figures(repeats))
    ratios["bytes_vs_naive_k4"] = (
        figures["bytes_per_transition"] / figures["naive_bytes_per_transition"]
    )

    with tempfile.TemporaryDirectory() as tmp:
        conf = None
        if args.no_shm:  # every session, through the pass-through Zenoh config file
            conf = str(Path(tmp) / "no_shm.json5")
            Path(conf).write_text("{ transport: { shared_memory: { enabled: false } } }")
        # the router runs in its own process, as deployed (PROTOCOL.md says why it must)
        with router_process(config_file=conf) as endpoint:
            for n in (1, 2, 4):
                console.print(f"end to end, {n} publisher(s) ...")
                ours: list[EndToEnd] = []
                raw: list[EndToEnd] = []
                for r in range(rounds):  # alternate so drifting load hits both alike
                    job = Job(endpoint, conf, f"bench-{n}-{r}", False, messages, args.batch)
                    ours.append(end_to_end(job, n))
                    if ours[-1].lost:
                        raise SystemExit(f"{ours[-1].lost} batches lost with {n} publishers")
                    raw.append(end_to_end(replace(job, run=f"bench-{n}-{r}-raw", raw=True), n))
                for prefix, runs in (("", ours), ("raw_", raw)):
                    figures.update(summarise(runs, prefix, n))
                figures[f"lost_batches_{n}_pub"] = 0
                f = figures
                ratios[f"time_vs_raw_{n}_pub"] = (
                    f[f"raw_transitions_per_s_{n}_pub"] / f[f"transitions_per_s_{n}_pub"]
                )
                ratios[f"cpu_vs_raw_{n}_pub"] = (
                    f[f"cpu_us_per_transition_{n}_pub"] / f[f"raw_cpu_us_per_transition_{n}_pub"]
                )
            console.print(f"weights latency, {args.weights_params:,} parameters ...")
            job = Job(endpoint, conf, "bench-weights", False, weight_msgs)
            ours_s = weights_latency(job, args.weights_params)
            raw_s = weights_latency(
                replace(job, run="bench-weights-raw", raw=True), args.weights_params
            )
    figures["batch_transitions"] = args.batch
    figures["weights_params"] = args.weights_params
    figures["weights_bytes"] = args.weights_params * 4
    figures["weights_latency_ms"] = ours_s * 1e3
    figures["raw_weights_latency_ms"] = raw_s * 1e3
    ratios["weights_latency_vs_raw"] = ours_s / raw_s

    title = f"protocol throughput ({'quick' if args.quick else 'full'}, batch {args.batch}"
    title += ", no shared memory)" if args.no_shm else ")"
    report(console, figures, ratios, title, args.weights_params)
    out = RESULTS if not args.no_shm else RESULTS.with_name("protocol_throughput_no_shm.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"figures": figures, "ratios": ratios, "machine": machine()}
    out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
