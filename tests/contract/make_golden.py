"""Golden vectors of protocol v1: one fixed example per message type, and their bytes.

``python tests/contract/make_golden.py`` rewrites ``tests/contract/golden/v1/``. Do that
only for a deliberate, documented change of the examples: the contract test fails
whenever the codec's bytes for these messages change, because every other
implementation of v1 (a user's simulator, a dashboard) depends on them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from protocol.codec import encode  # noqa: E402
from protocol.messages import (  # noqa: E402
    EvalResult,
    ExperienceBatch,
    ExplorationControl,
    LearnerStatus,
    Message,
    Metrics,
    Weights,
)

GOLDEN_DIR = Path(__file__).resolve().parent / "golden" / "v1"


def golden_messages() -> dict[str, Message]:
    """The examples, built only from exact values (no randomness, no clock)."""
    h, w = 4, 5  # small frames (k = 3) keep the fixture readable; the shape is data
    frames = (np.arange(4 * h * w, dtype=np.int64) * 7 % 256).astype(np.uint8).reshape(4, h, w)
    experience = ExperienceBatch(
        sim="sim-0",
        incarnation=1234567890123,
        seq=7,
        frame_ids=[10, 11, 12, 13],
        frames=frames,
        # an episode's last step (10: step 5), then a reset frame 12 and its first step
        stack=[[8, 9, 10], [12, 12, 12]],
        next_stack=[[9, 10, 11], [12, 12, 13]],
        sensors=[[1.5, 2.25, 10.0, 0.5, 1.0, 1.0], [3.0, 3.0, 4.0, 5.0, 0.0, 0.0]],
        next_sensors=[[1.25, 2.0, 9.5, 0.75, 1.125, 1.125], [3.0, 3.0, 3.75, 5.25, 1.0, 1.0]],
        action=[[1.18, 1.18], [-0.29, 0.89]],
        actor=[0, 2],
        rewards=[[1.0, 0.0, 0.0, -0.5], [0.0, 0.0, 1.0, 0.0]],
        meta_reward=[-1.0, -0.01],
        terminated=[True, False],
        truncated=[False, False],
        event=["crash", None],
        episode=[41, 42],
        step=[5, 0],
        weights_version=[3, 3],
    )
    weights = Weights(
        version=3,
        update_count=1500,
        arrays={
            "actors.0.fc1.weight": np.array([[0.5, -0.25, 0.125], [1.0, 2.0, -3.0]]),
            "actors.0.fc1.bias": np.array([0.0, -1.5]),
            "meta_critic.out.weight": np.array([[1e-3, -1e-3]]),
        },
        time_s=1700000000.25,
    )
    return {
        "ExperienceBatch": experience,
        "Weights": weights,
        "LearnerStatus": LearnerStatus(
            update_count=1500,
            transitions_inserted=1600,
            insert_limit=2100,
            replay_size=1600,
            ready=True,
            weights_version=3,
            replay_capacity=1000000,
            time_s=1700000001.5,
            episodes=40,
        ),
        "ExplorationControl": ExplorationControl(
            version=2,
            sigma=(0.2, 0.05, 0.125, 0.3),
            epsilon=0.55,
            eval_weights_version=3,
            eval_update_count=1500,
            eval_global_episode=84,
            time_s=1700000002.0,
        ),
        "EvalResult": EvalResult(
            kind="compound",
            episodes=10,
            weights_version=3,
            update_count=1500,
            global_episode=84,
            reward_mean=6.5,
            reward_std=4.25,
            steps_mean=120.5,
            success_rate=0.7,
            actor_reward_per_action=(0.75, 0.5, 0.625, 0.25),
            scenario="ApproachTarget",
            evaluator="eval-0",
            time_s=1700000003.0,
            details={"crash_rate": 0.2},
        ),
        "Metrics": Metrics(
            service="sim",
            instance="sim-0",
            run="exp1",
            time_s=1700000004.0,
            counters={"steps": 160000, "episodes": 42},
            gauges={"steps_per_s": 812.5, "weights_age_s": 0.25, "loss": None},
        ),
    }


def golden_path(name: str, msg: Message) -> Path:
    suffix = "msgpack" if isinstance(msg, ExperienceBatch | Weights) else "json"
    return GOLDEN_DIR / f"{name}.{suffix}"


def main() -> None:
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    for name, msg in golden_messages().items():
        path = golden_path(name, msg)
        path.write_bytes(encode(msg))
        print(f"wrote {path.relative_to(ROOT)} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
