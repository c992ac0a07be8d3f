"""Learner updates per second at batch 64 on 4-frame 64×64 uint8 images + 6 sensors,
against Stable-Baselines3's DDPG with ``CnnPolicy`` measured side by side.

Ours: single-task DDPG with the original CNN and with the proposed mlpconv net (default
sharing: conv part updated by the critic only), multi-DDPG with 3 and 12 actors,
h-DDPG with 4 actors (meta critic included), DQN (batch 64 here, for comparability).
Each times ``Learner.update`` on pre-built batches.

Baseline: SB3 DDPG, ``CnnPolicy`` with net_arch [400, 300] (the thesis's FC sizes),
``train_freq=1, gradient_steps=1`` — one gradient step per environment step, batch 64 —
on a tiny fake env whose observation is the 4×64×64 uint8 image Box alone (SB3's
CnnPolicy takes a Box image; its Dict policy would add an MLP extractor for the sensors,
so SB3 gets no sensors and slightly less work). SB3's figure includes its env step,
action prediction and replay insert/sample: the work one DDPG training step costs it.

Systems are timed in interleaved rounds (each round times every system once) and the
best round of each is kept, so machine noise hits all alike. The h-DDPG update's FLOPs
(and every other system's, SB3's env step included) are counted with torch's
FlopCounterMode; the h-DDPG update's achieved FLOP/s is compared with a large fp32 matmul
timed in the same run.

    .venv/bin/python bench/learner_updates.py            # ~4 minutes on 2 cores
    .venv/bin/python bench/learner_updates.py --quick    # < 1 minute

Writes bench/results/learner_updates.json.
"""

from __future__ import annotations

import os

# numpy's OpenBLAS threads spin-wait and fight torch's OpenMP threads for the same
# cores (updates/s drop up to 10x and vary wildly); numpy does no heavy BLAS work here.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from results_file import write_result

from agents.common.batch import Batch
from agents.common.device import configure_cpu
from agents.common.spec import ObsSpec
from agents.ddpg.config import DDPGConfig
from agents.ddpg.learning import DDPGLearner
from agents.dqn.config import DQNConfig
from agents.dqn.learning import DQNLearner
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.learning import HDDPGLearner
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.learning import MultiDDPGLearner
from hddpg.machine import describe_machine

BATCH = 64
SPEC = ObsSpec(frame_stack=4, image=True)
TARGETS = {"ddpg_proposed": 3.0, "hddpg_4": 1.5, "multi_ddpg_12": 1.0}


def machine() -> str:
    threads = f"torch {torch.__version__} ({torch.get_num_threads()} threads)"
    return describe_machine(
        ("stable-baselines3", "numpy", "pybullet", "eclipse-zenoh"), extra=(threads,)
    )


def random_batch(n_rewards: int, rng: np.random.Generator) -> Batch:
    def image() -> np.ndarray:
        return rng.integers(0, 256, (BATCH, 4, 64, 64), dtype=np.uint8)

    def sensors() -> np.ndarray:
        return rng.uniform(0, 5, (BATCH, 6)).astype(np.float32)

    return Batch(
        image=image(),
        sensors=sensors(),
        action=rng.uniform(-5, 5, (BATCH, 2)).astype(np.float32),
        actor=rng.integers(0, n_rewards, BATCH).astype(np.int64),
        rewards=rng.integers(0, 2, (BATCH, n_rewards)).astype(np.float32),
        meta_reward=rng.normal(0, 1, BATCH).astype(np.float32),
        next_image=image(),
        next_sensors=sensors(),
        terminated=rng.random(BATCH) < 0.05,
        truncated=np.zeros(BATCH, bool),
    )


def our_learners() -> dict[str, tuple[object, int]]:
    """name -> (learner, reward-vector width)."""
    return {
        "ddpg_original_cnn": (DDPGLearner(DDPGConfig(network="original_cnn"), SPEC, "cpu"), 1),
        "ddpg_proposed": (DDPGLearner(DDPGConfig(), SPEC, "cpu"), 1),
        "multi_ddpg_3": (MultiDDPGLearner(MultiDDPGConfig(n_actors=3), SPEC, "cpu"), 3),
        "multi_ddpg_12": (MultiDDPGLearner(MultiDDPGConfig(n_actors=12), SPEC, "cpu"), 12),
        "hddpg_4": (HDDPGLearner(HDDPGConfig(n_actors=4), SPEC, "cpu"), 4),
        "dqn": (DQNLearner(DQNConfig(batch_size=BATCH), SPEC, "cpu"), 4),
    }


def learner_timer(learner, n_rewards: int, rng: np.random.Generator) -> Callable[[int], float]:
    batches = [random_batch(n_rewards, rng) for _ in range(4)]
    for b in batches:  # warm-up: oneDNN primitives, allocator
        learner.update(b)

    def run(n: int) -> float:
        t0 = time.perf_counter()
        for i in range(n):
            learner.update(batches[i % len(batches)])
        return n / (time.perf_counter() - t0)

    return run


def sb3_timer() -> Callable[[int], float]:
    import gymnasium as gym
    from stable_baselines3 import DDPG

    class FakeImageEnv(gym.Env):
        """Random 4×64×64 uint8 frames; episodes of 50 steps."""

        observation_space = gym.spaces.Box(0, 255, (4, 64, 64), np.uint8)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

        def __init__(self) -> None:
            self.rng, self.t = np.random.default_rng(0), 0

        def _obs(self) -> np.ndarray:
            return self.rng.integers(0, 256, (4, 64, 64), dtype=np.uint8)

        def reset(self, *, seed=None, options=None):
            self.t = 0
            return self._obs(), {}

        def step(self, action):
            self.t += 1
            return self._obs(), 0.0, False, self.t >= 50, {}

    model = DDPG(
        "CnnPolicy",
        FakeImageEnv(),
        buffer_size=2_000,
        learning_starts=BATCH,
        batch_size=BATCH,
        train_freq=1,
        gradient_steps=1,
        policy_kwargs={"net_arch": [400, 300]},
        device="cpu",
        verbose=0,
    )
    model.learn(BATCH + 8)

    def run(n: int) -> float:
        t0 = time.perf_counter()
        model.learn(n, reset_num_timesteps=False)
        return n / (time.perf_counter() - t0)

    return run


def count_flops(step: Callable[[], object]) -> float:
    """FLOPs of one call (matmuls and convolutions, forward and backward)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step()
    return float(counter.get_total_flops())


def matmul_flops_per_s(n: int, reps: int) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = 0.0
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = max(best, 2 * n**3 / (time.perf_counter() - t0))
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer, shorter rounds (< 1 min)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    args = parser.parse_args(argv)
    configure_cpu(args.threads)
    rounds, n_ours, n_sb3 = (2, 6, 6) if args.quick else (5, 20, 16)

    from rich.console import Console
    from rich.progress import track
    from rich.table import Table

    console = Console()
    rng = np.random.default_rng(0)
    learners = our_learners()
    timers = {name: learner_timer(lrn, g, rng) for name, (lrn, g) in learners.items()}
    timers["sb3_ddpg_cnn"] = sb3_timer()
    best = dict.fromkeys(timers, 0.0)
    for _ in track(range(rounds), description="interleaved rounds", console=console):
        for name, run in timers.items():
            best[name] = max(best[name], run(n_sb3 if name.startswith("sb3") else n_ours))

    gflop = {
        name: count_flops(lambda lrn=lrn, g=g: lrn.update(random_batch(g, rng))) / 1e9
        for name, (lrn, g) in learners.items()
    }
    gflop["sb3_ddpg_cnn"] = count_flops(lambda: timers["sb3_ddpg_cnn"](1)) / 1e9
    flops = gflop["hddpg_4"] * 1e9
    matmul = matmul_flops_per_s(1024 if args.quick else 2048, 3 if args.quick else 5)
    achieved = flops * best["hddpg_4"]

    sb3 = best["sb3_ddpg_cnn"]
    table = Table(title=f"Learner updates/s, batch {BATCH}, 4×64×64 uint8 + 6 sensors, CPU")
    for col in ("system", "updates/s", "× SB3", "target", "GFLOP/update", "GFLOP/s"):
        table.add_column(col, justify="left" if col == "system" else "right")
    for name, v in best.items():
        target = TARGETS.get(name)
        table.add_row(
            name,
            f"{v:.2f}",
            f"{v / sb3:.2f}",
            "" if target is None else f">= {target:.1f}",
            f"{gflop[name]:.2f}",
            f"{gflop[name] * v:.1f}",
        )
    console.print(table)
    console.print(
        f"h-DDPG update: {flops / 1e9:.2f} GFLOP, {achieved / 1e9:.1f} GFLOP/s achieved vs "
        f"{matmul / 1e9:.1f} GFLOP/s fp32 matmul ({100 * achieved / matmul:.0f} %)"
    )
    result = {
        "figures": {
            **{f"{k}_updates_per_s": round(v, 3) for k, v in best.items()},
            **{f"{k}_gflop_per_update": round(v, 4) for k, v in gflop.items()},
            "hddpg_achieved_gflops": round(achieved / 1e9, 2),
            "matmul_fp32_gflops": round(matmul / 1e9, 2),
        },
        "ratios": {
            **{f"{k}_vs_sb3": round(v / sb3, 3) for k, v in best.items() if k != "sb3_ddpg_cnn"},
            "hddpg_flops_vs_matmul": round(achieved / matmul, 3),
        },
    }
    write_result("learner_updates", result["figures"], result["ratios"], machine(),
                 quick=args.quick)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
