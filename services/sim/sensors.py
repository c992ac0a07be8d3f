"""The robot's sensors: front camera, four-ray range sensor, and a top-down view.

Camera: TinyRenderer straight at 64x64 (no shadows, no segmentation mask), converted to
greyscale uint8 with opencv. TinyRenderer drops triangles with a vertex behind the
camera, so a floor mesh under the robot would vanish from its own camera; the floor and
the sky are therefore painted from the depth buffer instead: a pixel where nothing was
drawn is floor grey if its viewing ray points down, sky grey otherwise. This is exact for
a flat infinite floor and costs ~0.05 ms.

Range sensor: four horizontal rays (in the robot's frame) from a point 3 cm above the top
plate, in the order [left, right, front, back], as metres from the sensor (the robot's
centre) to the first obstacle, 10 m when nothing is hit (§3.5, Fig 3.4: 0..10 m).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from services.sim.robot import CAMERA_FOV_DEG, CAMERA_POSITION_M, RANGE_SENSOR_POSITION_M
from services.sim.world import FLOOR_GREY, SKY_GREY, Layout

IMAGE_SIZE = 64
RANGE_MAX_M = 10.0
CAMERA_NEAR_M = 0.05
CAMERA_FAR_M = 15.0

# Flat, bright lighting: shading should not hide what an object is.
_LIGHT = {
    "lightDirection": (-1.0, -2.0, 3.0),
    "lightAmbientCoeff": 0.8,
    "lightDiffuseCoeff": 0.2,
    "lightSpecularCoeff": 0.0,
    "shadow": 0,
}


def rotation(quaternion: tuple[float, ...]) -> np.ndarray:
    """3x3 rotation matrix (world from body) of an (x, y, z, w) quaternion."""
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class Camera:
    """The front camera: ``frame(position, quaternion)`` -> uint8 (64, 64) greyscale."""

    def __init__(self, client: int, size: int = IMAGE_SIZE) -> None:
        import pybullet as p

        self._p = p
        self.client = client
        self.size = size
        self._projection = p.computeProjectionMatrixFOV(
            CAMERA_FOV_DEG, 1.0, CAMERA_NEAR_M, CAMERA_FAR_M
        )
        half = math.tan(math.radians(CAMERA_FOV_DEG) / 2)
        centres = (2 * np.arange(size) + 1) / size - 1
        self._ray_right = centres[None, :] * half  # columns, left to right
        self._ray_up = -centres[:, None] * half  # rows, top to bottom
        self._mount = np.asarray(CAMERA_POSITION_M)
        self._floor = np.uint8(round(FLOOR_GREY * 255))
        self._sky = np.uint8(round(SKY_GREY * 255))

    def frame(self, position: tuple[float, ...], quaternion: tuple[float, ...]) -> np.ndarray:
        rot = rotation(quaternion)
        forward, left, up = rot[:, 0], rot[:, 1], rot[:, 2]
        eye = np.asarray(position) + rot @ self._mount
        view = self._p.computeViewMatrix(eye, eye + forward, up)
        _, _, rgba, depth, _ = self._p.getCameraImage(
            self.size,
            self.size,
            view,
            self._projection,
            renderer=self._p.ER_TINY_RENDERER,
            flags=self._p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
            **_LIGHT,
        )
        grey = cv2.cvtColor(np.asarray(rgba, dtype=np.uint8), cv2.COLOR_RGBA2GRAY)
        empty = np.asarray(depth) >= 1.0
        if empty.any():
            # z of each pixel's viewing ray: forward + x * right + y * up, right = -left
            ray_z = forward[2] - self._ray_right * left[2] + self._ray_up * up[2]
            grey[empty & (ray_z < 0)] = self._floor
            grey[empty & (ray_z >= 0)] = self._sky
        return grey


class RangeSensor:
    """Four rays [left, right, front, back] -> float32 metres in [0, 10]."""

    _DIRECTIONS = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0]], dtype=np.float64)

    def __init__(self, client: int) -> None:
        import pybullet as p

        self._p = p
        self.client = client
        self._mount = np.asarray(RANGE_SENSOR_POSITION_M)

    def read(self, position: tuple[float, ...], quaternion: tuple[float, ...]) -> np.ndarray:
        rot = rotation(quaternion)
        origin = np.asarray(position) + rot @ self._mount
        ends = origin + (self._DIRECTIONS @ rot.T) * RANGE_MAX_M
        hits = self._p.rayTestBatch([origin] * 4, ends.tolist(), physicsClientId=self.client)
        out = np.array(
            [h[2] * RANGE_MAX_M if h[0] >= 0 else RANGE_MAX_M for h in hits], dtype=np.float32
        )
        return np.clip(out, 0.0, RANGE_MAX_M)


def top_down(client: int, layout: Layout, size_px: int = 320, margin_m: float = 0.6) -> np.ndarray:
    """An orthographic RGB picture of the whole layout from above (x right, y up), covering
    +-(outer half size + margin_m) metres; returns uint8 (size_px, size_px, 3)."""
    import pybullet as p

    half = layout.outer_half_size_m + margin_m
    # a far camera with a narrow field of view is nearly orthographic (TinyRenderer
    # ignores orthographic matrices); object tops at 0.5 m appear ~2 % too large
    height = 40.0
    fov_deg = math.degrees(2 * math.atan(half / height))
    view = p.computeViewMatrix((0, 0, height), (0, 0, 0), (0, 1, 0))
    proj = p.computeProjectionMatrixFOV(fov_deg, 1.0, height - 2.0, height + 1.0)
    _, _, rgba, depth, _ = p.getCameraImage(
        size_px,
        size_px,
        view,
        proj,
        renderer=p.ER_TINY_RENDERER,
        flags=p.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
        **_LIGHT,
    )
    rgb = np.array(np.asarray(rgba, dtype=np.uint8)[:, :, :3])
    rgb[np.asarray(depth) >= 1.0] = round(FLOOR_GREY * 255)
    return rgb


def top_down_extent_m(layout: Layout, margin_m: float = 0.6) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) in metres of the picture ``top_down`` returns."""
    half = layout.outer_half_size_m + margin_m
    return (-half, half, -half, half)
