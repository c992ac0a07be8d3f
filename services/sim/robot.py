"""The simulated Pioneer 3AT: geometry, masses, URDF, wheel motors and friction.

The robot is built from simple shapes with the real robot's dimensions (ARCHITECTURE §2):
a chassis box between the wheels, a top plate over them (together 0.51 x 0.50 x 0.277 m),
and four wheels of radius 0.111 m on a 0.39 m track and 0.27 m wheelbase. Left and right
wheel pairs are each driven by one action value under velocity control (skid steer).

``urdf_text()`` generates the URDF from the constants below; the checked-in
``p3at.urdf`` is that text (a test keeps them equal; regenerate with
``python -m services.sim.robot``). Friction and motor constants are not in the URDF:
``Robot`` applies them after loading, so the calibration lives in one place here.

Calibration (pinned by tests/sim/test_calibration.py, measured over steady driving):
the thesis's [1.18, 1.18] drives at ~0.26 m/s and [-0.29, 0.89] turns at ~27.7 °/s
(§5.8). Forward driving hardly slips (1.18 units is 0.2596 m/s of wheel surface speed);
turning is where skid-steer slip matters: an ideal differential drive would turn at
38 °/s, the real robot turns at 27.7 °/s because the wheels scrub sideways. The constants
that set this are ``WHEEL_LATERAL_FRICTION``, ``WHEEL_ANISOTROPIC_FRICTION`` and
``MOTOR_MAX_TORQUE_NM`` (see their comments and services/sim/README.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.sim.units import THESIS_ACTION_MAX, THESIS_UNIT_MPS

URDF_PATH = Path(__file__).with_name("p3at.urdf")

# --- geometry (metres), Pioneer 3AT data sheet / ARCHITECTURE §2 -------------------------
WHEEL_RADIUS_M = 0.111
WHEEL_WIDTH_M = 0.095
TRACK_M = 0.39  # left-right distance between wheel centres
WHEELBASE_M = 0.27  # front-rear distance between axles
BODY_LENGTH_M = 0.51  # bumper to bumper
BODY_WIDTH_M = 0.50  # outside of the wheels / top plate
BODY_HEIGHT_M = 0.277  # floor to top plate
CHASSIS_SIZE_M = (0.51, 0.28, 0.15)  # the box between the wheels (with bumpers)
CHASSIS_BOTTOM_M = 0.085  # ground clearance of the chassis box
TOP_PLATE_SIZE_M = (0.42, 0.50, 0.032)  # the deck over the wheels

# --- masses (kg): 12 kg in all, like the real robot with one battery ----------------------
CHASSIS_MASS_KG = 10.0
WHEEL_MASS_KG = 0.5
CHASSIS_COM_HEIGHT_M = 0.14  # batteries and motors sit low

# --- contact and motors (the calibration; see the module docstring) -----------------------
WHEEL_LATERAL_FRICTION = 1.0
WHEEL_ANISOTROPIC_FRICTION = (1.0, 0.55, 1.0)
WHEEL_SPINNING_FRICTION = 0.0
WHEEL_ROLLING_FRICTION = 0.0
CHASSIS_LATERAL_FRICTION = 0.5
MOTOR_MAX_TORQUE_NM = 10.0

# --- sensor mounts ------------------------------------------------------------------------
# pybullet reports a base's pose at its centre of mass, so mounts are given in that frame
# (x forward, y left, z up, origin at the chassis COM, CHASSIS_COM_HEIGHT_M above the floor).
CAMERA_HEIGHT_M = 0.2
CAMERA_POSITION_M = (BODY_LENGTH_M / 2 + 0.005, 0.0, CAMERA_HEIGHT_M - CHASSIS_COM_HEIGHT_M)
CAMERA_FOV_DEG = 60.0
RANGE_SENSOR_HEIGHT_M = BODY_HEIGHT_M + 0.03
RANGE_SENSOR_POSITION_M = (0.0, 0.0, RANGE_SENSOR_HEIGHT_M - CHASSIS_COM_HEIGHT_M)

WHEEL_NAMES = ("front_left", "rear_left", "front_right", "rear_right")
BASE_HEIGHT_M = CHASSIS_COM_HEIGHT_M
"""Height above the floor of the base pose pybullet reports (the chassis' centre of mass)
when the robot stands on its wheels."""


def _box_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z = size
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def _wheel_inertia(mass: float) -> tuple[float, float, float]:
    """Solid cylinder with its axis along y (the axle)."""
    r, h = WHEEL_RADIUS_M, WHEEL_WIDTH_M
    across = mass * (3 * r * r + h * h) / 12
    return (across, mass * r * r / 2, across)


def wheel_offsets_m() -> dict[str, tuple[float, float]]:
    """Wheel centre (x, y) in the base frame, by wheel name."""
    hx, hy = WHEELBASE_M / 2, TRACK_M / 2
    return {
        "front_left": (hx, hy),
        "rear_left": (-hx, hy),
        "front_right": (hx, -hy),
        "rear_right": (-hx, -hy),
    }


def footprint_corners_m() -> np.ndarray:
    """The 4 corners (x, y) of the robot's 0.51 x 0.50 footprint in the base frame."""
    hx, hy = BODY_LENGTH_M / 2, BODY_WIDTH_M / 2
    return np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy]])


SWEEP_RADIUS_M = math.hypot(BODY_LENGTH_M / 2, BODY_WIDTH_M / 2)
"""Radius of the circle the footprint sweeps when the robot turns on the spot."""


def urdf_text() -> str:
    """The robot's URDF, generated from this module's constants."""
    cx, cy, cz = CHASSIS_SIZE_M
    chassis_z = CHASSIS_BOTTOM_M + cz / 2 - WHEEL_RADIUS_M
    px, py, pz = TOP_PLATE_SIZE_M
    plate_z = BODY_HEIGHT_M - pz / 2 - WHEEL_RADIUS_M
    com_z = CHASSIS_COM_HEIGHT_M - WHEEL_RADIUS_M
    ixx, iyy, izz = _box_inertia(CHASSIS_MASS_KG, (BODY_LENGTH_M, BODY_WIDTH_M, 0.2))
    wxx, wyy, wzz = _wheel_inertia(WHEEL_MASS_KG)

    def f(v: float) -> str:
        return f"{v:.6g}"

    chassis = f"""  <link name="base_link">
    <inertial>
      <origin xyz="0 0 {f(com_z)}"/>
      <mass value="{f(CHASSIS_MASS_KG)}"/>
      <inertia ixx="{f(ixx)}" ixy="0" ixz="0" iyy="{f(iyy)}" iyz="0" izz="{f(izz)}"/>
    </inertial>
    <visual>
      <origin xyz="0 0 {f(chassis_z)}"/>
      <geometry><box size="{f(cx)} {f(cy)} {f(cz)}"/></geometry>
      <material name="red"><color rgba="0.75 0.1 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 {f(plate_z)}"/>
      <geometry><box size="{f(px)} {f(py)} {f(pz)}"/></geometry>
      <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 {f(chassis_z)}"/>
      <geometry><box size="{f(cx)} {f(cy)} {f(cz)}"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 {f(plate_z)}"/>
      <geometry><box size="{f(px)} {f(py)} {f(pz)}"/></geometry>
    </collision>
  </link>
"""
    wheels = []
    for name, (x, y) in wheel_offsets_m().items():
        wheels.append(f"""  <link name="{name}_wheel">
    <inertial>
      <mass value="{f(WHEEL_MASS_KG)}"/>
      <inertia ixx="{f(wxx)}" ixy="0" ixz="0" iyy="{f(wyy)}" iyz="0" izz="{f(wzz)}"/>
    </inertial>
    <visual>
      <origin rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="{f(WHEEL_RADIUS_M)}" length="{f(WHEEL_WIDTH_M)}"/></geometry>
      <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>
    </visual>
    <collision>
      <origin rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="{f(WHEEL_RADIUS_M)}" length="{f(WHEEL_WIDTH_M)}"/></geometry>
    </collision>
  </link>
  <joint name="{name}_axle" type="continuous">
    <parent link="base_link"/>
    <child link="{name}_wheel"/>
    <origin xyz="{f(x)} {f(y)} 0"/>
    <axis xyz="0 1 0"/>
  </joint>
""")
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by services/sim/robot.py (urdf_text); do not edit by hand. -->\n"
        '<robot name="pioneer3at">\n' + chassis + "".join(wheels) + "</robot>\n"
    )


@dataclass(frozen=True)
class Pose2D:
    """The robot's pose on the floor: position (m), heading (rad, CCW from +x), tilt (deg)."""

    x_m: float
    y_m: float
    yaw_rad: float
    tilt_deg: float = 0.0


class Robot:
    """The loaded robot in one pybullet client: commands its wheels and reads its state."""

    def __init__(self, client: int, urdf_path: Path = URDF_PATH) -> None:
        import pybullet as p

        self._p = p
        self.client = client
        self.body = p.loadURDF(
            str(urdf_path),
            basePosition=(0.0, 0.0, BASE_HEIGHT_M),
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
        joints = {
            p.getJointInfo(self.body, j, physicsClientId=client)[1].decode(): j
            for j in range(p.getNumJoints(self.body, physicsClientId=client))
        }
        self.wheel_joints = tuple(joints[f"{n}_axle"] for n in WHEEL_NAMES)
        self.left_joints = self.wheel_joints[:2]
        self.right_joints = self.wheel_joints[2:]
        p.changeDynamics(
            self.body, -1, lateralFriction=CHASSIS_LATERAL_FRICTION, physicsClientId=client
        )
        for j in self.wheel_joints:
            p.changeDynamics(
                self.body,
                j,
                lateralFriction=WHEEL_LATERAL_FRICTION,
                spinningFriction=WHEEL_SPINNING_FRICTION,
                rollingFriction=WHEEL_ROLLING_FRICTION,
                anisotropicFriction=WHEEL_ANISOTROPIC_FRICTION,
                physicsClientId=client,
            )
        self._forces = [MOTOR_MAX_TORQUE_NM] * 4
        self.command((0.0, 0.0))

    def command(self, thesis_action: np.ndarray | tuple[float, float]) -> None:
        """Set the wheel speed targets from an action in thesis units [left, right]."""
        left, right = np.clip(
            np.asarray(thesis_action, dtype=np.float64), -THESIS_ACTION_MAX, THESIS_ACTION_MAX
        )
        wl = float(left) * THESIS_UNIT_MPS / WHEEL_RADIUS_M
        wr = float(right) * THESIS_UNIT_MPS / WHEEL_RADIUS_M
        self._p.setJointMotorControlArray(
            self.body,
            self.wheel_joints,
            self._p.VELOCITY_CONTROL,
            targetVelocities=(wl, wl, wr, wr),
            forces=self._forces,
            physicsClientId=self.client,
        )

    def pose(self) -> Pose2D:
        """Current pose on the floor, with the base's tilt from upright in degrees."""
        return pose_from(*self.base_state())

    def base_state(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """pybullet's base position and (x, y, z, w) orientation, as the sensors need them."""
        return self._p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)

    def wheel_speeds_thesis(self) -> tuple[float, float]:
        """Measured wheel surface speed of the left and right pair, in thesis units."""
        states = self._p.getJointStates(self.body, self.wheel_joints, physicsClientId=self.client)
        w = [s[1] for s in states]
        scale = WHEEL_RADIUS_M / THESIS_UNIT_MPS
        return ((w[0] + w[1]) * 0.5 * scale, (w[2] + w[3]) * 0.5 * scale)

    def place(self, x_m: float, y_m: float, yaw_rad: float, roll_rad: float = 0.0) -> None:
        """Teleport the robot at rest onto the floor: pose, base velocity and wheels reset."""
        p = self._p
        orn = p.getQuaternionFromEuler((roll_rad, 0.0, yaw_rad))
        p.resetBasePositionAndOrientation(
            self.body, (x_m, y_m, BASE_HEIGHT_M), orn, physicsClientId=self.client
        )
        p.resetBaseVelocity(self.body, (0, 0, 0), (0, 0, 0), physicsClientId=self.client)
        for j in self.wheel_joints:
            p.resetJointState(self.body, j, 0.0, 0.0, physicsClientId=self.client)
        self.command((0.0, 0.0))


def pose_from(position: tuple[float, ...], quaternion: tuple[float, ...]) -> Pose2D:
    """Pose2D from a pybullet base position and (x, y, z, w) quaternion, without pybullet."""
    qx, qy, qz, qw = quaternion
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    # tilt = angle between the base's z axis and the world's z axis
    up_z = 1.0 - 2.0 * (qx * qx + qy * qy)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
    return Pose2D(float(position[0]), float(position[1]), yaw, tilt)


if __name__ == "__main__":
    URDF_PATH.write_text(urdf_text())
    print(f"wrote {URDF_PATH}")
