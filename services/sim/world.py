"""The walled arenas: their geometry (pure data) and the pybullet world built from it.

A ``Layout`` is plain geometry — walls, door sides, the target and the decoy as boxes and
cylinders on the floor, and the doorways — so the scripted controller, the pictures and
the tests can reason about it without pybullet. ``World`` builds one layout once in its
own pybullet client (floor, one static obstacle body, visuals, the robot), saves that
state, and per episode restores it and places the robot: no ``resetSimulation``.

Colours are grey levels (the camera is greyscale): the floor is dark, walls light grey,
door sides dark grey, the target white (a round cylinder) and the decoy black (a square
box). In a 64x64 image the target is the brightest thing in the arena and the decoy the
darkest, so brightness alone tells them apart; their outlines differ too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from services.sim.robot import SWEEP_RADIUS_M, Pose2D, Robot

WALL_THICKNESS_M = 0.1
WALL_HEIGHT_M = 0.5
OBJECT_HEIGHT_M = 0.5
TARGET_RADIUS_M = 0.15
DECOY_SIZE_M = 0.3  # side of the square decoy box
DOOR_WIDTH_M = 1.0  # clear opening; the robot is 0.50 m wide
DOOR_SIDE_LENGTH_M = 0.1  # the dark wall ends that frame each opening

BASIC_HALF_SIZE_M = 6.0
"""12 x 12 m: the obstacle-free space of the basic tasks (§3.5, §4.4). The thesis gives no
size; its Fig 3.4 does: one reading has 2.64 m to the left wall and 8.93 m to the right
(~12 m across with the robot), and front/back readings reach 7.5 m. In a 6 m arena a
straight actor at full speed (0.55 m per step) reaches a wall in ~5 steps, which caps its
average reward per action at (5 - 0.5) / 6 = 0.75 however well it has learned."""
COMPOUND_HALF_SIZE_M = 2.0  # 4 x 4 m: compound tasks take ~10-25 steps (§5.6)

# Grey levels 0..1; under the camera's lighting a face shows 80-100 % of its level.
FLOOR_GREY = 0.3  # ~77 in the image
SKY_GREY = 0.5  # ~128 (painted flat, see sensors.py)
WALL_GREY = 0.7  # ~143-178
DOOR_SIDE_GREY = 0.15  # ~31-38
TARGET_GREY = 1.0  # ~204-255: the brightest thing in view
DECOY_GREY = 0.02  # ~4-5: the darkest

START_CLEARANCE_M = 0.1
"""Start poses keep this much room beyond the robot's turning circle from every obstacle,
so the robot can always turn on the spot before it must drive."""

PieceKind = Literal["wall", "door_side", "target", "decoy"]


@dataclass(frozen=True)
class Piece:
    """One static thing standing on the floor (axis-aligned box or upright cylinder)."""

    kind: PieceKind
    shape: Literal["box", "cylinder"]
    center_m: tuple[float, float]
    size_m: tuple[float, float, float]  # box: x, y, z extents; cylinder: 2r, 2r, height
    grey: float

    @property
    def radius_m(self) -> float:
        """Cylinder radius; for a box, the radius of its footprint's circumcircle."""
        if self.shape == "cylinder":
            return self.size_m[0] / 2
        return math.hypot(self.size_m[0], self.size_m[1]) / 2

    def distance_m(self, x: float, y: float) -> float:
        """Distance on the floor from (x, y) to this piece's outline (0 inside)."""
        dx, dy = x - self.center_m[0], y - self.center_m[1]
        if self.shape == "cylinder":
            return max(0.0, math.hypot(dx, dy) - self.radius_m)
        ex = max(0.0, abs(dx) - self.size_m[0] / 2)
        ey = max(0.0, abs(dy) - self.size_m[1] / 2)
        return math.hypot(ex, ey)


@dataclass(frozen=True)
class Doorway:
    """An opening in a wall: the centre of the gap on the wall's inner face, the unit
    normal pointing out of the arena, and the clear width."""

    center_m: tuple[float, float]
    outward: tuple[float, float]
    width_m: float


@dataclass(frozen=True)
class Layout:
    """A scenario's static world: inner faces of the walls at +-half_size_m."""

    name: str
    half_size_m: float
    pieces: tuple[Piece, ...]
    doorways: tuple[Doorway, ...] = ()

    def first(self, kind: PieceKind) -> Piece | None:
        return next((p for p in self.pieces if p.kind == kind), None)

    @property
    def target(self) -> Piece | None:
        return self.first("target")

    @property
    def decoy(self) -> Piece | None:
        return self.first("decoy")

    @property
    def outer_half_size_m(self) -> float:
        """Half size to the outer faces of the walls."""
        return self.half_size_m + WALL_THICKNESS_M

    def clearance_m(self, x: float, y: float) -> float:
        """Free distance on the floor from (x, y) to the nearest piece."""
        return min(p.distance_m(x, y) for p in self.pieces)


@dataclass(frozen=True)
class GroundTruth:
    """What the scripted controller and the pictures know that the agent does not: the
    robot's true pose and the scenario's layout (``env.unwrapped.ground_truth()``)."""

    pose: Pose2D
    layout: Layout
    steps: int


def walls(
    half_size_m: float, door_width_m: float | None = None
) -> tuple[list[Piece], list[Doorway]]:
    """Four walls whose inner faces are at +-half_size_m, optionally each with a centred
    doorway framed by two dark door sides."""
    mid = half_size_m + WALL_THICKNESS_M / 2
    full = 2 * (half_size_m + WALL_THICKNESS_M)  # walls overlap at the corners
    pieces: list[Piece] = []
    doorways: list[Doorway] = []
    for nx, ny in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        if door_width_m is None:
            pieces.append(_wall_piece("wall", (nx, ny), mid, (-full / 2, full / 2), WALL_GREY))
            continue
        g, d = door_width_m / 2, DOOR_SIDE_LENGTH_M
        for kind, span, grey in (
            ("wall", (-full / 2, -g - d), WALL_GREY),
            ("door_side", (-g - d, -g), DOOR_SIDE_GREY),
            ("door_side", (g, g + d), DOOR_SIDE_GREY),
            ("wall", (g + d, full / 2), WALL_GREY),
        ):
            pieces.append(_wall_piece(kind, (nx, ny), mid, span, grey))
        doorways.append(Doorway((half_size_m * nx, half_size_m * ny), (nx, ny), door_width_m))
    return pieces, doorways


def _wall_piece(
    kind: PieceKind, normal: tuple[int, int], mid_m: float, span_m: tuple[float, float], grey: float
) -> Piece:
    """A stretch [span_m] of the wall whose mid-line is mid_m out along ``normal``."""
    nx, ny = normal
    c, length = (span_m[0] + span_m[1]) / 2, span_m[1] - span_m[0]
    if ny != 0:  # the wall runs along x
        return Piece(kind, "box", (c, mid_m * ny), (length, WALL_THICKNESS_M, WALL_HEIGHT_M), grey)
    return Piece(kind, "box", (mid_m * nx, c), (WALL_THICKNESS_M, length, WALL_HEIGHT_M), grey)


def target(x_m: float, y_m: float) -> Piece:
    """The white cylinder to approach."""
    d = 2 * TARGET_RADIUS_M
    return Piece("target", "cylinder", (x_m, y_m), (d, d, OBJECT_HEIGHT_M), TARGET_GREY)


def decoy(x_m: float, y_m: float) -> Piece:
    """The black square box that must not be touched."""
    s = DECOY_SIZE_M
    return Piece("decoy", "box", (x_m, y_m), (s, s, OBJECT_HEIGHT_M), DECOY_GREY)


def basic_layout() -> Layout:
    """§3.5/§4.4: an obstacle-free walled space, 12 x 12 m."""
    pieces, _ = walls(BASIC_HALF_SIZE_M)
    return Layout("basic", BASIC_HALF_SIZE_M, tuple(pieces))


def approach_object_layout() -> Layout:
    """§5.5 scenario 1: one target in the middle of a 4 x 4 m walled space."""
    pieces, _ = walls(COMPOUND_HALF_SIZE_M)
    return Layout("approach_object", COMPOUND_HALF_SIZE_M, (*pieces, target(0.0, 0.0)))


def approach_target_layout() -> Layout:
    """§5.5 scenario 2: the target and a decoy, 1.8 m apart, in a 4 x 4 m walled space."""
    pieces, _ = walls(COMPOUND_HALF_SIZE_M)
    return Layout(
        "approach_target",
        COMPOUND_HALF_SIZE_M,
        (*pieces, target(-0.9, 0.0), decoy(0.9, 0.0)),
    )


def doorway_escape_layout() -> Layout:
    """§5.5 scenario 3: a 4 x 4 m walled space with a doorway in the middle of each wall."""
    pieces, doorways = walls(COMPOUND_HALF_SIZE_M, DOOR_WIDTH_M)
    return Layout("doorway_escape", COMPOUND_HALF_SIZE_M, tuple(pieces), tuple(doorways))


def start_is_free(layout: Layout, x_m: float, y_m: float) -> bool:
    """True when the robot standing at (x, y) can turn on the spot without touching
    anything, with START_CLEARANCE_M to spare."""
    return layout.clearance_m(x_m, y_m) >= SWEEP_RADIUS_M + START_CLEARANCE_M


class World:
    """One layout and the robot in their own headless pybullet client.

    Built once; ``reset_robot`` restores the state saved right after building (positions,
    velocities, contact caches: everything pybullet keeps) and places the robot, so every
    episode starts from the same physics state and the same seed gives the same episode.
    """

    def __init__(self, layout: Layout) -> None:
        import pybullet as p

        from services.sim import physics

        self._p = p
        self.layout = layout
        self.client = c = physics.connect()
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.floor = p.createMultiBody(0, plane, physicsClientId=c)
        # the camera paints the floor itself (see sensors.py); collision bodies would
        # otherwise be drawn with a default colour
        p.changeVisualShape(self.floor, -1, rgbaColor=(0, 0, 0, 0), physicsClientId=c)
        p.changeDynamics(
            self.floor, -1, lateralFriction=physics.FLOOR_LATERAL_FRICTION, physicsClientId=c
        )
        self.obstacles = self._build_obstacles()
        self.visuals = [self._build_visual(piece) for piece in layout.pieces]
        self.robot = Robot(c)
        for _ in range(physics.SUBSTEPS_PER_STEP // 2):  # let it settle on its wheels
            p.stepSimulation(physicsClientId=c)
        self._saved_state = p.saveState(physicsClientId=c)

    def _build_obstacles(self) -> int:
        """Every piece as one static compound body: one contact query per substep."""
        p, c = self._p, self.client
        kinds = [
            p.GEOM_CYLINDER if q.shape == "cylinder" else p.GEOM_BOX for q in self.layout.pieces
        ]
        shape = p.createCollisionShapeArray(
            shapeTypes=kinds,
            radii=[q.size_m[0] / 2 for q in self.layout.pieces],
            halfExtents=[[s / 2 for s in q.size_m] for q in self.layout.pieces],
            lengths=[q.size_m[2] for q in self.layout.pieces],
            collisionFramePositions=[
                [q.center_m[0], q.center_m[1], q.size_m[2] / 2] for q in self.layout.pieces
            ],
            physicsClientId=c,
        )
        body = p.createMultiBody(0, shape, physicsClientId=c)
        p.changeVisualShape(body, -1, rgbaColor=(0, 0, 0, 0), physicsClientId=c)
        return body

    def _build_visual(self, piece: Piece) -> int:
        p, c = self._p, self.client
        rgba = [piece.grey, piece.grey, piece.grey, 1.0]
        if piece.shape == "cylinder":
            vis = p.createVisualShape(
                p.GEOM_CYLINDER,
                radius=piece.size_m[0] / 2,
                length=piece.size_m[2],
                rgbaColor=rgba,
                physicsClientId=c,
            )
        else:
            vis = p.createVisualShape(
                p.GEOM_BOX,
                halfExtents=[s / 2 for s in piece.size_m],
                rgbaColor=rgba,
                physicsClientId=c,
            )
        pos = (piece.center_m[0], piece.center_m[1], piece.size_m[2] / 2)
        return p.createMultiBody(0, -1, vis, basePosition=pos, physicsClientId=c)

    def reset_robot(self, x_m: float, y_m: float, yaw_rad: float, roll_rad: float = 0.0) -> None:
        """Restore the built world's physics state and put the robot at rest at a pose."""
        self._p.restoreState(self._saved_state, physicsClientId=self.client)
        self.robot.place(x_m, y_m, yaw_rad, roll_rad)

    def advance(self, substeps: int) -> tuple[int, Piece | None]:
        """Run up to ``substeps`` physics steps, checking for contact with any obstacle
        after each; stop at the first contact. Returns (substeps run, piece touched)."""
        step, contacts = self._p.stepSimulation, self._p.getContactPoints
        robot, obstacles, c = self.robot.body, self.obstacles, self.client
        for i in range(substeps):
            step(physicsClientId=c)
            hit = contacts(robot, obstacles, physicsClientId=c)
            if hit:
                return i + 1, self.piece_near(hit[0][6])
        return substeps, None

    def piece_near(self, point: tuple[float, ...]) -> Piece:
        """The piece whose outline is closest to a world point (names a contact)."""
        return min(self.layout.pieces, key=lambda q: q.distance_m(point[0], point[1]))

    def close(self) -> None:
        if self.client >= 0:
            self._p.disconnect(physicsClientId=self.client)
            self.client = -1


def random_start(layout: Layout, rng: np.random.Generator, ok=None, tries: int = 10_000):
    """A uniformly random free start (x, y, yaw) from ``rng``; ``ok(x, y, yaw)`` may veto
    starts (e.g. ones already succeeding). Deterministic for a given generator state."""
    lim = layout.half_size_m - SWEEP_RADIUS_M - START_CLEARANCE_M
    for _ in range(tries):
        x, y = rng.uniform(-lim, lim, size=2)
        yaw = rng.uniform(-math.pi, math.pi)
        if start_is_free(layout, x, y) and (ok is None or ok(x, y, yaw)):
            return float(x), float(y), float(yaw)
    raise RuntimeError(f"no free start pose found in layout {layout.name!r}")
