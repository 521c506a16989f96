"""The surface the cup's lip is probed on: every object as the camera renders it.

pybullet's rays hit collision geometry, and a mesh object's collision geometry is its convex
decomposition (V-HACD, at most 64 vertices a hull): flat facets about a centimetre across on a
piece of fruit. The camera renders the full mesh. A lip laid across a crease between two facets
reads one or two millimetres of non-planarity that neither the camera nor a real cup meets: on
the YCB orange, the ring's median distance from its plane is 1.06 mm on the hull and 0.35 mm on
the mesh (docs/suction-model.md).

So the seal is judged in a second pybullet world that holds the scenery and a static copy of
each object, moved to the object's current pose before each probe: a mesh object as a triangle
mesh of its visual mesh, a primitive or a URDF object as its own collision shapes (they are
exact). The dynamics world is not touched, so the physics and every arrangement stay as they were.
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


class RenderedSurface:
    """Static copies of a scene's objects and scenery in their own pybullet client, for rays."""

    def __init__(self, client: int, bin_size_m: tuple[float, float, float], wall_thickness_m: float) -> None:
        self.client = client
        build_bin(client, bin_size_m, wall_thickness_m)
        self._shapes: dict[str, int] = {}
        #: (the scene's body, its kind's name) -> the copy's body; a body id the scene reuses
        #: after a reset for another kind gets a new copy.
        self._copies: dict[tuple[int, str], int] = {}
        self._labels: dict[int, int] = {}

    def _shape(self, kind: ObjectKind) -> int:
        import pybullet as p

        if kind.name not in self._shapes:
            if kind.primitive is not None:
                shape = primitive_collision_shape(self.client, kind.primitive)
            else:
                mesh = kind.visual_mesh or kind.collision_mesh
                shape = p.createCollisionShape(p.GEOM_MESH, fileName=str(mesh),
                                               flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=self.client)  # fmt: skip
            if shape < 0:
                raise SimulationError(f"pybullet could not make the rendered surface of {kind.name!r}")
            self._shapes[kind.name] = shape
        return self._shapes[kind.name]

    def _copy(self, kind: ObjectKind) -> int:
        import pybullet as p

        if kind.urdf is not None:
            return p.loadURDF(str(kind.urdf), globalScaling=kind.scale, useFixedBase=True,
                              physicsClientId=self.client)  # fmt: skip
        return p.createMultiBody(0, self._shape(kind), physicsClientId=self.client)

    def sync(self, scene_client: int, objects: Mapping[int, PlacedObject]) -> None:
        """Match the copies to ``objects`` (body id -> placed object) at their poses in
        ``scene_client`` now. A URDF object's copy follows its base only."""
        import pybullet as p

        wanted = {(body, placed.kind.name) for body, placed in objects.items()}
        for key in [k for k in self._copies if k not in wanted]:
            copy = self._copies.pop(key)
            self._labels.pop(copy, None)
            p.removeBody(copy, physicsClientId=self.client)
        for body, placed in objects.items():
            key = (body, placed.kind.name)
            if key not in self._copies:
                self._copies[key] = self._copy(placed.kind)
            copy = self._copies[key]
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene_client)
            p.resetBasePositionAndOrientation(copy, pos, orn, physicsClientId=self.client)
            self._labels[copy] = placed.index

    def label(self, body: int) -> int:
        """A copy's body id as the seal model labels it: object index, ``SCENERY`` or ``NOTHING``."""
        if body < 0:
            return NOTHING
        return self._labels.get(body, SCENERY)
