"""pybullet bodies that more than one world builds: the tote and table, and primitive shapes."""

from __future__ import annotations

from sim_collect.catalog import Primitive


def _static_box(client: int, half: tuple[float, float, float], pos: tuple[float, float, float],
                rgba: tuple[float, float, float, float]) -> int:  # fmt: skip
    import pybullet as p

    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    return p.createMultiBody(0, col, vis, basePosition=pos, physicsClientId=client)


def build_bin(client: int, bin_size_m: tuple[float, float, float], wall_thickness_m: float) -> None:
    """The table and the tote (inner size ``bin_size_m``, floor at z = 0), static, in ``client``."""
    lx, ly, lz = bin_size_m
    t = wall_thickness_m
    wall = (0.55, 0.55, 0.58, 1.0)
    _static_box(client, (1.0, 1.0, 0.01), (0.0, 0.0, -t - 0.01), (0.35, 0.33, 0.30, 1.0))  # table
    _static_box(client, (lx / 2 + t, ly / 2 + t, t / 2), (0.0, 0.0, -t / 2), (0.62, 0.60, 0.56, 1.0))
    for sx in (-1, 1):
        _static_box(client, (t / 2, ly / 2 + t, lz / 2), (sx * (lx / 2 + t / 2), 0.0, lz / 2), wall)
    for sy in (-1, 1):
        _static_box(client, (lx / 2, t / 2, lz / 2), (0.0, sy * (ly / 2 + t / 2), lz / 2), wall)


def primitive_collision_shape(client: int, primitive: Primitive) -> int:
    """A box, cylinder or sphere collision shape (sizes as ``Primitive`` gives them)."""
    import pybullet as p

    size = primitive.size
    if primitive.shape == "box":
        return p.createCollisionShape(p.GEOM_BOX, halfExtents=[s / 2 for s in size], physicsClientId=client)
    if primitive.shape == "cylinder":
        return p.createCollisionShape(p.GEOM_CYLINDER, radius=size[0], height=size[1], physicsClientId=client)
    return p.createCollisionShape(p.GEOM_SPHERE, radius=size[0], physicsClientId=client)
