"""The surface the cup's lip is probed on: every object as the camera renders it.

pybullet's rays hit collision geometry, and a mesh object's collision geometry is its convex
decomposition (V-HACD, at most 64 vertices a hull). The camera renders the full mesh. On a piece
of fruit the hull's flat facets are about a centimetre across, and a lip laid across a crease
between two reads a millimetre or two of non-planarity; across a concavity (a banana's inner
curve) the hull bridges air. Neither the camera nor a real cup meets either.

So the seal is judged in a second pybullet world that holds the scenery and a static copy of
each object, moved to the object's current pose before each probe: a mesh object as a triangle
mesh of its visual mesh, a primitive as its own (exact) collision shape, and a URDF object as its
URDF's collision shapes (a mesh there is its convex hull, so a URDF object is probed as before).
The dynamics world is not touched: the physics and every arrangement stay as they were.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from sim_collect.bodies import build_bin, primitive_collision_shape
from sim_collect.catalog import ObjectKind
from sim_collect.errors import SimulationError
from sim_collect.seal import NOTHING, SCENERY

if TYPE_CHECKING:
    from sim_collect.scene import PlacedObject


#: Where a copy waits while no object needs it: far below the bin, out of every ray's way.
_PARKED = (0.0, 0.0, -100.0)


class RenderedSurface:
    """Static copies of a scene's objects and scenery in their own pybullet client, for rays."""

    def __init__(self, client: int, bin_size_m: tuple[float, float, float], wall_thickness_m: float) -> None:
        self.client = client
        build_bin(client, bin_size_m, wall_thickness_m)
        # Keyed by the kind itself, not its name: a reset scene may reuse a name for another shape.
        self._shapes: dict[ObjectKind, int] = {}
        #: (the scene's body, its kind) -> the copy's body; a body id the scene reuses after a
        #: reset for another kind gets another copy.
        self._copies: dict[tuple[int, ObjectKind], int] = {}
        #: Copies no object needs now, by kind, parked: reused rather than removed, since pybullet
        #: keeps a removed URDF's shapes (memory would grow with every pick).
        self._spare: dict[ObjectKind, list[int]] = {}
        self._labels: dict[int, int] = {}

    def _shape(self, kind: ObjectKind) -> int:
        import pybullet as p

        if kind not in self._shapes:
            if kind.primitive is not None:
                shape = primitive_collision_shape(self.client, kind.primitive)
            else:
                mesh = kind.visual_mesh or kind.collision_mesh
                shape = p.createCollisionShape(p.GEOM_MESH, fileName=str(mesh),
                                               flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=self.client)  # fmt: skip
            if shape < 0:
                raise SimulationError(f"pybullet could not make the rendered surface of {kind.name!r}")
            self._shapes[kind] = shape
        return self._shapes[kind]

    def _copy(self, kind: ObjectKind) -> int:
        import pybullet as p

        if spare := self._spare.get(kind):
            return spare.pop()
        if kind.urdf is not None:
            return p.loadURDF(str(kind.urdf), globalScaling=kind.scale, useFixedBase=True,
                              physicsClientId=self.client)  # fmt: skip
        return p.createMultiBody(0, self._shape(kind), physicsClientId=self.client)

    def sync(self, scene_client: int, objects: Mapping[int, PlacedObject]) -> None:
        """Match the copies to ``objects`` (body id -> placed object) at their poses in
        ``scene_client`` now. A URDF object's copy follows its base only."""
        import pybullet as p

        c = self.client
        wanted = {(body, placed.kind) for body, placed in objects.items()}
        for key in [k for k in self._copies if k not in wanted]:
            copy = self._copies.pop(key)
            del self._labels[copy]
            p.resetBasePositionAndOrientation(copy, _PARKED, (0, 0, 0, 1), physicsClientId=c)
            self._spare.setdefault(key[1], []).append(copy)
        for body, placed in objects.items():
            key = (body, placed.kind)
            if key not in self._copies:
                self._copies[key] = self._copy(placed.kind)
            copy = self._copies[key]
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene_client)
            p.resetBasePositionAndOrientation(copy, pos, orn, physicsClientId=c)
            self._labels[copy] = placed.index
        # Refresh the copies' bounding boxes as a stepped world has them (with the shapes'
        # margins), so that a ray grazing an edge hits or misses as it would in the scene's world.
        p.performCollisionDetection(physicsClientId=c)

    def label(self, body: int) -> int:
        """A copy's body id as the seal model labels it: object index, ``SCENERY`` or ``NOTHING``."""
        if body < 0:
            return NOTHING
        return self._labels.get(body, SCENERY)
