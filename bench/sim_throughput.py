"""Simulator throughput: env steps/s against the raw PyBullet work they are made of.

One env step is, in PyBullet calls, one wheel command, the 120 physics substeps of the
0.5 s control period, one 64x64 TinyRenderer frame and one batch of four rays. The raw
baseline makes exactly those calls in a loop on the same world (same bodies, same robot,
built by services.sim.world.World) with nothing else; the env adds the contact check
after every substep, the motion measure, rewards, events, observation assembly and the
Gymnasium API. Both drive the same random actions and start a new episode (a state
restore and a random pose) as often; they run in alternating blocks, side by side, so
machine noise hits both alike. Target: the env costs at most 30 % more than raw.

    .venv/bin/python bench/sim_throughput.py            # ~2 minutes
    .venv/bin/python bench/sim_throughput.py --quick    # < 1 minute

Writes bench/results/sim_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from hddpg.machine import describe_machine

RESULTS = Path(__file__).with_name("results") / "sim_throughput.json"
SCENARIO = "ApproachTarget"


def machine() -> str:
    return describe_machine(("pybullet", "gymnasium", "numpy", "torch", "eclipse-zenoh"))


def env_block(env, actions: np.ndarray) -> float:
    """Seconds per env step over a block of steps (episodes reset as they end)."""
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - t0) / len(actions)


class RawWork:
    """The same PyBullet calls an env step makes, and nothing else."""

    def __init__(self, camera: bool) -> None:
        import pybullet as p

        from services.sim import physics, robot, sensors, units, world

        self.p = p
        self.world = world.World(world.approach_target_layout())
        self.client = self.world.client
        self.body = self.world.robot.body
        self.joints = self.world.robot.wheel_joints
        self.substeps = physics.SUBSTEPS_PER_STEP
        self.camera = camera
        self.projection = p.computeProjectionMatrixFOV(
            robot.CAMERA_FOV_DEG, 1.0, sensors.CAMERA_NEAR_M, sensors.CAMERA_FAR_M
        )
        # env action -> wheel rad/s
        self.scale = units.THESIS_ACTION_MAX * units.THESIS_UNIT_MPS / robot.WHEEL_RADIUS_M
        self.torque = robot.MOTOR_MAX_TORQUE_NM
        self.camera_mount = np.asarray(robot.CAMERA_POSITION_M)
        self.range_mount = np.asarray(robot.RANGE_SENSOR_POSITION_M)
        self.rng = np.random.default_rng(1)
        self.world.reset_robot(0.0, -1.2, 0.0)

    def block(self, actions: np.ndarray, episode_steps: int) -> float:
        p, c, body = self.p, self.client, self.body
        t0 = time.perf_counter()
        for i, a in enumerate(actions):
            if i % episode_steps == episode_steps - 1:
                self.world.reset_robot(*self.rng.uniform(-1.2, 1.2, 2), 0.0)
            wl, wr = float(a[0]) * self.scale, float(a[1]) * self.scale
            p.setJointMotorControlArray(
                body, self.joints, p.VELOCITY_CONTROL, targetVelocities=(wl, wl, wr, wr),
                forces=(self.torque,) * 4, physicsClientId=c,
            )  # fmt: skip
            for _ in range(self.substeps):
                p.stepSimulation(physicsClientId=c)
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=c)
            rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            if self.camera:
                eye = np.asarray(pos) + rot @ self.camera_mount
                view = p.computeViewMatrix(eye, eye + rot[:, 0], rot[:, 2])
                p.getCameraImage(
                    64, 64, view, self.projection, renderer=p.ER_TINY_RENDERER,
                    flags=p.ER_NO_SEGMENTATION_MASK, shadow=0, physicsClientId=c,
                )  # fmt: skip
            origin = np.asarray(pos) + rot @ self.range_mount
            dirs = np.array([rot[:, 1], -rot[:, 1], rot[:, 0], -rot[:, 0]])
            p.rayTestBatch([origin] * 4, (origin + 10 * dirs).tolist(), physicsClientId=c)
        return (time.perf_counter() - t0) / len(actions)

    def close(self) -> None:
        self.world.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short run (under a minute)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    steps, rounds = (150, 3) if args.quick else (600, 5)

    from rich.console import Console
    from rich.progress import track
    from rich.table import Table

    from services.sim import make_env

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 2)).astype(np.float32)
    times: dict[str, list[float]] = {
        k: [] for k in ("env_cam", "raw_cam", "env_nocam", "raw_nocam")
    }
    envs = {True: make_env(SCENARIO, seed=0), False: make_env(SCENARIO, image=False, seed=0)}
    raws = {True: RawWork(camera=True), False: RawWork(camera=False)}
    lengths = []
    try:
        for env in envs.values():
            env.reset()
            env_block(env, actions[:20])  # warm up
        for raw in raws.values():
            raw.block(actions[:20], 20)
        # raw episodes as long as the env's random-action episodes turn out to be
        probe = envs[False]
        probe.reset(seed=123)
        n = 0
        for a in np.tile(actions, (3, 1)):
            n += 1
            *_, terminated, truncated, _ = probe.step(a)
            if terminated or truncated:
                lengths.append(n)
                n = 0
                probe.reset()
        episode_steps = max(2, round(statistics.mean(lengths))) if lengths else 50
        for _ in track(range(rounds), description="measuring"):
            for camera in (True, False):
                tag = "cam" if camera else "nocam"
                times[f"env_{tag}"].append(env_block(envs[camera], actions))
                times[f"raw_{tag}"].append(raws[camera].block(actions, episode_steps))
        t0 = time.perf_counter()
        for seed in range(200):
            envs[True].reset(seed=seed)
        reset_ms = (time.perf_counter() - t0) / 200 * 1e3
    finally:
        for env in envs.values():
            env.close()
        for raw in raws.values():
            raw.close()

    per_step = {k: statistics.median(v) for k, v in times.items()}
    figures = {
        "env_steps_per_s_camera": 1 / per_step["env_cam"],
        "raw_steps_per_s_camera": 1 / per_step["raw_cam"],
        "env_steps_per_s_no_camera": 1 / per_step["env_nocam"],
        "raw_steps_per_s_no_camera": 1 / per_step["raw_nocam"],
        "env_reset_ms_camera": reset_ms,
        "episode_steps_random_actions": float(episode_steps),
        "simulated_seconds_per_wall_second_camera": 0.5 / per_step["env_cam"],
    }
    ratios = {
        "env_over_raw_camera": per_step["env_cam"] / per_step["raw_cam"],
        "env_over_raw_no_camera": per_step["env_nocam"] / per_step["raw_nocam"],
    }
    result = {"figures": figures, "ratios": ratios, "machine": machine()}

    table = Table(title=f"simulator throughput ({SCENARIO}, 0.5 s control period, 120 substeps)")
    table.add_column("")
    table.add_column("env steps/s", justify="right")
    table.add_column("raw PyBullet steps/s", justify="right")
    table.add_column("env time / raw time", justify="right")
    for label, tag in (("with camera", "camera"), ("without camera", "no_camera")):
        ratio = ratios[f"env_over_raw_{tag}"]
        table.add_row(
            label,
            f"{figures[f'env_steps_per_s_{tag}']:.1f}",
            f"{figures[f'raw_steps_per_s_{tag}']:.1f}",
            f"{ratio:.3f} ({(ratio - 1) * 100:+.1f} %)",
        )
    console = Console()
    console.print(table)
    console.print(f"reset with camera: {reset_ms:.2f} ms; {result['machine']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
