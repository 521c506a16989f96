"""The simulated bin: a 50 x 30 x 15 cm tote on a table, objects dropped into it, the camera above.

Everything goes through one pybullet client whose id is passed in, so several scenes (or
worker processes) never share state; the lip's rays go to a second client the scene makes for
itself (``rendered_surface``, see ``surface.py``). ``arrange`` rebuilds the world from scratch with
``resetSimulation``: an arrangement depends only on the generator's state, which is what makes
an episode reproducible from its seed.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_collect.bodies import build_bin, primitive_collision_shape
from sim_collect.camera import CameraPreset, RenderedFrame, render
from sim_collect.catalog import Catalog, ObjectKind
from sim_collect.errors import SimulationError
from sim_collect.seal import NOTHING, SCENERY
from sim_collect.surface import RenderedSurface
from suction_data.episode.records import Pose
from suction_data.errors import ConfigError
from suction_data.geometry import REGION_SIZE, PixelBox

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class SceneConfig:
    """The bin, the clutter and the physics."""

    #: Inner size of the bin (length along world x, width along y, depth), metres.
    bin_size_m: tuple[float, float, float] = (0.50, 0.30, 0.15)
    wall_thickness_m: float = 0.01
    #: Objects per arrangement, drawn uniformly from this inclusive range.
    objects: tuple[int, int] = (20, 30)
    #: Objects are dropped in batches of this many, each batch settling a little first.
    drop_batch: int = 6
    #: ``"flat"``: each object is dropped resting on one of its six faces with a random yaw, as
    #: items tossed into a tote mostly lie; ``"random"``: a uniformly random orientation.
    drop_orientation: str = "flat"
    #: Physics step; pybullet's default, at which its contact model is tuned.
    time_step_s: float = 1.0 / 240.0
    solver_iterations: int = 30
    #: The scene is settled when no object moves faster than these.
    settle_speed_m_s: float = 0.02
    settle_spin_rad_s: float = 0.2
    #: Longest settling after a drop or a pick before the scene is used anyway.
    settle_max_s: float = 1.5

    def __post_init__(self) -> None:
        if len(self.bin_size_m) != 3 or not all(s > 0 for s in self.bin_size_m):
            raise ConfigError(f"bin_size_m must be three positive lengths, got {self.bin_size_m}")
        lo, hi = self.objects
        if not 1 <= lo <= hi <= 200:
            raise ConfigError(f"objects must be a range 1 <= min <= max <= 200, got {self.objects}")
        if not 0 < self.time_step_s <= 0.02:
            raise ConfigError(f"time_step_s must be in (0, 0.02], got {self.time_step_s}")
        if self.drop_orientation not in ("flat", "random"):
            raise ConfigError(f"drop_orientation must be 'flat' or 'random', got {self.drop_orientation!r}")
        if self.drop_batch < 1 or self.solver_iterations < 1 or self.wall_thickness_m <= 0:
            raise ConfigError("drop_batch, solver_iterations and wall_thickness_m must be positive")


@dataclass(frozen=True)
class PlacedObject:
    """An object in the bin: its index in this arrangement (stable for the episode), its kind
    and its pybullet body."""

    index: int
    kind: ObjectKind
    body: int


def _nothing() -> None:
    pass


def _disconnect_quietly(client: int) -> None:
    import pybullet as p

    if p.isConnected(physicsClientId=client):
        p.disconnect(physicsClientId=client)


def disconnect(client: int) -> None:
    """End a client that ``connect`` made (nothing if it has ended)."""
    _disconnect_quietly(client)


def connect(gui: bool = False) -> int:
    """A new pybullet client: DIRECT (headless) unless ``gui``."""
    import pybullet as p

    client = p.connect(p.GUI if gui else p.DIRECT)
    if client < 0:
        raise SimulationError("pybullet could not start (is another GUI client open?)")
    return client


class BinScene:
    """A bin of objects in one pybullet client, with an overhead camera."""

    def __init__(self, client: int, config: SceneConfig, catalog: Catalog, camera: CameraPreset) -> None:
        self.client = client
        self.config = config
        self.catalog = catalog
        self.camera = camera
        self.camera_pose: Pose = camera.extrinsics()
        self.roi = self._bin_roi()
        self.objects: dict[int, PlacedObject] = {}
        self.steps = 0
        self._next_index = 0
        self._shapes: dict[str, tuple[int, int]] = {}
        self._surface: RenderedSurface | None = None
        self._close_surface: Callable[[], object] = _nothing

    # -- geometry ---------------------------------------------------------------------------

    @property
    def rim_z(self) -> float:
        return self.config.bin_size_m[2]

    def _bin_roi(self) -> PixelBox:
        """The bin's inner opening (at rim height) in the image; an impossible camera fails here."""
        lx, ly, lz = self.config.bin_size_m[0] / 2, self.config.bin_size_m[1] / 2, self.config.bin_size_m[2]
        rim = np.array([[-lx, -ly, lz], [lx, -ly, lz], [lx, ly, lz], [-lx, ly, lz]])
        floor = rim.copy()
        floor[:, 2] = 0.0
        uv = self.camera.project(np.vstack([rim, floor]), self.camera_pose)
        w, h = self.camera.width, self.camera.height
        if uv.min() < 0 or uv[:, 0].max() > w - 1 or uv[:, 1].max() > h - 1:
            raise ConfigError(
                f"camera {self.camera.name!r} does not see the whole bin: its corners project to "
                f"u {uv[:, 0].min():.0f}..{uv[:, 0].max():.0f}, v {uv[:, 1].min():.0f}..{uv[:, 1].max():.0f} "
                f"in a {w}x{h} image (raise the camera or shorten the focal length)"
            )
        # Two pixels in from the rim's projection, so that no pixel of the wall tops is inside.
        box = PixelBox(
            math.ceil(uv[:4, 0].min()) + 2,
            math.ceil(uv[:4, 1].min()) + 2,
            math.floor(uv[:4, 0].max()) - 1,
            math.floor(uv[:4, 1].max()) - 1,
        )
        if box.width < REGION_SIZE or box.height < REGION_SIZE:
            raise ConfigError(
                f"camera {self.camera.name!r} sees the bin as {box.width}x{box.height} px; region "
                f"candidates need at least {REGION_SIZE} px each way (lower the camera)"
            )
        return box

    def inside_bin(self, xyz: np.ndarray) -> bool:
        lx, ly, _ = (s / 2 for s in self.config.bin_size_m)
        return bool(abs(xyz[0]) < lx and abs(xyz[1]) < ly and -0.005 < xyz[2] < self.rim_z + 0.05)

    # -- building ---------------------------------------------------------------------------

    def _build_bin(self) -> None:
        build_bin(self.client, self.config.bin_size_m, self.config.wall_thickness_m)

    def _shape(self, kind: ObjectKind) -> tuple[int, int]:
        import pybullet as p

        if kind.name in self._shapes:
            return self._shapes[kind.name]
        c = self.client
        if kind.primitive is not None:
            col = primitive_collision_shape(c, kind.primitive)
            shape, size = kind.primitive.shape, kind.primitive.size
            if shape == "box":
                vis = p.createVisualShape(
                    p.GEOM_BOX, halfExtents=[s / 2 for s in size], rgbaColor=kind.rgba, physicsClientId=c
                )
            elif shape == "cylinder":
                vis = p.createVisualShape(p.GEOM_CYLINDER, radius=size[0], length=size[1], rgbaColor=kind.rgba,
                                          physicsClientId=c)  # fmt: skip
            else:
                vis = p.createVisualShape(
                    p.GEOM_SPHERE, radius=size[0], rgbaColor=kind.rgba, physicsClientId=c
                )
        else:
            assert kind.collision_mesh is not None
            col = p.createCollisionShape(p.GEOM_MESH, fileName=str(kind.collision_mesh), physicsClientId=c)
            vis = p.createVisualShape(
                p.GEOM_MESH, fileName=str(kind.visual_mesh or kind.collision_mesh), rgbaColor=kind.rgba,
                physicsClientId=c,
            )  # fmt: skip
        if col < 0 or vis < 0:
            raise SimulationError(f"pybullet could not make a shape for object kind {kind.name!r}")
        self._shapes[kind.name] = (col, vis)
        return col, vis

    def spawn(self, kind: ObjectKind, position: np.ndarray, orientation: np.ndarray) -> PlacedObject:
        """Add one object at a pose (used by ``arrange`` and by tests that build cases by hand)."""
        import pybullet as p

        c = self.client
        if kind.urdf is not None:
            body = p.loadURDF(str(kind.urdf), position.tolist(), orientation.tolist(),
                              globalScaling=kind.scale, physicsClientId=c)  # fmt: skip
            if kind.mass_kg is not None:
                p.changeDynamics(body, -1, mass=kind.mass_kg, physicsClientId=c)
        else:
            col, vis = self._shape(kind)
            body = p.createMultiBody(kind.mass_kg, col, vis, basePosition=position.tolist(),
                                     baseOrientation=orientation.tolist(), physicsClientId=c)  # fmt: skip
        p.changeDynamics(body, -1, lateralFriction=kind.friction, physicsClientId=c)
        placed = PlacedObject(self._next_index, kind, body)
        self._next_index += 1
        self.objects[body] = placed
        return placed

    def reset_world(self) -> None:
        """An empty bin: resets the simulation, the clock and the object list."""
        import pybullet as p

        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.config.time_step_s, numSolverIterations=self.config.solver_iterations,
            deterministicOverlappingPairs=1, physicsClientId=c,
        )  # fmt: skip
        self._shapes.clear()
        self.objects.clear()
        self.steps = 0
        self._next_index = 0
        self._build_bin()

    def arrange(self, rng: np.random.Generator) -> None:
        """A fresh arrangement: an empty bin, then N objects dropped in batches and settled."""
        self.reset_world()
        lo, hi = self.config.objects
        n = int(rng.integers(lo, hi + 1))
        kinds = self.catalog.kinds
        lx, ly, _ = self.config.bin_size_m
        margin = 0.05
        placed = 0
        while placed < n:
            batch = min(self.config.drop_batch, n - placed)
            for j in range(batch):
                kind = kinds[int(rng.integers(len(kinds)))]
                pos = np.array([
                    rng.uniform(-lx / 2 + margin, lx / 2 - margin),
                    rng.uniform(-ly / 2 + margin, ly / 2 - margin),
                    self.rim_z + 0.05 + 0.07 * j,
                ])  # fmt: skip
                self.spawn(kind, pos, self._drop_orientation(rng))
            placed += batch
            self.step(int(0.35 / self.config.time_step_s))
        self.settle()
        self._remove_strays()

    def _drop_orientation(self, rng: np.random.Generator) -> np.ndarray:
        if self.config.drop_orientation == "random":
            q = rng.normal(size=4)
            return q / np.linalg.norm(q)
        # One of the six faces down (a quarter or half turn about x or y), a random yaw, and a
        # few degrees of wobble so that objects do not land perfectly square.
        import pybullet as p

        face = int(rng.integers(6))
        roll, pitch = [
            (0, 0),
            (math.pi, 0),
            (math.pi / 2, 0),
            (-math.pi / 2, 0),
            (0, math.pi / 2),
            (0, -math.pi / 2),
        ][face]
        wobble = rng.normal(0.0, math.radians(4.0), size=2)
        q_face = p.getQuaternionFromEuler([roll + wobble[0], pitch + wobble[1], 0.0])
        q_yaw = p.getQuaternionFromEuler([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
        _, q = p.multiplyTransforms([0, 0, 0], q_yaw, [0, 0, 0], q_face)
        return np.asarray(q)

    def _remove_strays(self) -> None:
        """Objects that bounced out of the bin are not part of the arrangement."""
        import pybullet as p

        for body in list(self.objects):
            pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
            if not self.inside_bin(np.asarray(pos)):
                self.remove(body)

    # -- stepping ---------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        import pybullet as p

        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)
        self.steps += n

    @property
    def sim_time_ns(self) -> int:
        """The simulation clock: physics steps so far, in nanoseconds."""
        return round(self.steps * self.config.time_step_s * NS_PER_S)

    def settle(self, max_s: float | None = None) -> None:
        """Step until nothing moves (or ``max_s`` of simulated time has passed)."""
        import pybullet as p

        limit = int((self.config.settle_max_s if max_s is None else max_s) / self.config.time_step_s)
        chunk = 12
        for _ in range(0, limit, chunk):
            self.step(chunk)
            moving = False
            for body in self.objects:
                lin, ang = p.getBaseVelocity(body, physicsClientId=self.client)
                if (
                    math.hypot(*lin) > self.config.settle_speed_m_s
                    or math.hypot(*ang) > self.config.settle_spin_rad_s
                ):
                    moving = True
                    break
            if not moving:
                return

    def remove(self, body: int) -> None:
        """Take an object out of the bin (a picked object is placed elsewhere: out of the scene)."""
        import pybullet as p

        p.removeBody(body, physicsClientId=self.client)
        del self.objects[body]

    # -- looking ----------------------------------------------------------------------------

    def rendered_surface(self) -> RenderedSurface:
        """The objects as the camera renders them, at their poses now, for the lip's rays. Its
        own pybullet client is made on first use; ``close`` (or the scene's end) disconnects it."""
        if self._surface is None:
            client = connect()
            self._close_surface = weakref.finalize(self, _disconnect_quietly, client)
            self._surface = RenderedSurface(client, self.config.bin_size_m, self.config.wall_thickness_m)
        self._surface.sync(self.client, self.objects)
        return self._surface

    def close(self) -> None:
        """Disconnect the rendered surface's client (the scene's own client is the caller's)."""
        if self._surface is not None:
            self._close_surface()  # a finalizer runs once: not again when the scene is collected
            self._surface = None

    def label(self, body: int) -> int:
        """A body id as the seal model labels it: object index, ``SCENERY`` or ``NOTHING``."""
        if body < 0:
            return NOTHING
        placed = self.objects.get(body)
        return placed.index if placed is not None else SCENERY

    def by_index(self, index: int) -> PlacedObject:
        for placed in self.objects.values():
            if placed.index == index:
                return placed
        raise KeyError(index)

    def render(self) -> RenderedFrame:
        """A clean RGB-D render of the bin as it is now."""
        return render(self.client, self.camera, self.camera_pose)
