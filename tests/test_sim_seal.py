"""The seal and wrench model on constructed cases: each failure for its own recorded reason."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim_collect import seal
from sim_collect.camera import d435_overhead
from sim_collect.catalog import ObjectKind, Primitive, primitives_catalog
from sim_collect.cup import CupConfig, attempt_pick, probe
from sim_collect.meshes import write_obj
from sim_collect.scene import BinScene, SceneConfig, connect
from sim_collect.seal import RingProbe, SealParams, evaluate_seal

UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


@pytest.fixture
def scene():
    client = connect()
    s = BinScene(client, SceneConfig(), primitives_catalog(), d435_overhead())
    s.reset_world()
    yield s
    s.close()
    p.disconnect(physicsClientId=client)


def box(scene: BinScene, size, xyz, mass=0.2, orientation=UPRIGHT):
    kind = ObjectKind(f"box{len(scene.objects)}", mass, primitive=Primitive("box", tuple(size)))
    return scene.spawn(kind, np.asarray(xyz, float), np.asarray(orientation, float))


def pick(scene: BinScene, xy, cup: CupConfig | None = None):
    scene.settle(1.0)
    return attempt_pick(scene, xy, cup or CupConfig())


def test_flat_box_face_holds_and_leaves_the_bin(scene):
    placed = box(scene, (0.10, 0.08, 0.04), (0.0, 0.0, 0.02))
    result = pick(scene, (0.0, 0.0))
    assert result.outcome == seal.HELD and result.held
    assert result.pressure_kpa == pytest.approx(60.0)
    assert result.object_index == placed.index
    assert result.values["tilt_deg"] < 1.0 and result.values["planarity_m"] < 1e-4
    assert placed.body not in scene.objects  # the picked object left the bin


def test_edge_of_a_box_fails_as_edge(scene):
    box(scene, (0.10, 0.08, 0.04), (0.0, 0.0, 0.02))
    result = pick(scene, (0.05 - 0.004, 0.0))  # the lip hangs 6 mm over the edge
    assert result.outcome == seal.EDGE and not result.held
    assert 0 < result.values["ring_on_object"] < 1
    assert result.values["ring_drop_m"] > 0.03


def test_gap_between_two_boxes_fails_as_gap(scene):
    box(scene, (0.06, 0.08, 0.04), (-0.033, 0.0, 0.02))
    box(scene, (0.06, 0.08, 0.04), (0.033, 0.0, 0.02))  # a 6 mm gap at x = 0
    result = pick(scene, (0.0, 0.0))
    assert result.outcome == seal.GAP
    assert result.values["ring_on_other_objects"] > 0.2


def test_face_tilted_past_the_limit_fails_as_tilt(scene):
    limit = SealParams().max_tilt_deg
    q = p.getQuaternionFromEuler([0.0, math.radians(limit + 8), 0.0])
    # A static ramp: a thin heavy slab resting on a wedge would slide; freeze it with mass 0.
    kind = ObjectKind("ramp", 0.2, primitive=Primitive("box", (0.16, 0.10, 0.01)))
    placed = scene.spawn(kind, np.array([0.0, 0.0, 0.06]), np.asarray(q))
    p.changeDynamics(placed.body, -1, mass=0, physicsClientId=scene.client)
    result = attempt_pick(scene, (0.0, 0.0), CupConfig())
    assert result.outcome == seal.TILT
    assert result.values["tilt_deg"] == pytest.approx(limit + 8, abs=0.5)


def test_object_smaller_than_the_cup_fails_as_small_object(scene):
    box(scene, (0.012, 0.012, 0.03), (0.0, 0.0, 0.015))  # 12 mm < 20 mm cup
    result = pick(scene, (0.0, 0.0))
    assert result.outcome == seal.SMALL_OBJECT
    assert result.values["ring_on_object"] == 0


def test_object_too_heavy_for_the_vacuum_fails_as_too_heavy(scene):
    cup = CupConfig()
    heavy = cup.pull_n / seal.GRAVITY * 1.2
    box(scene, (0.10, 0.08, 0.04), (0.0, 0.0, 0.02), mass=heavy)
    result = pick(scene, (0.0, 0.0), cup)
    assert result.outcome == seal.TOO_HEAVY
    assert result.values["normal_load_n"] > result.values["vacuum_force_n"]


def test_heavy_object_picked_off_centre_fails_on_torque(scene):
    box(scene, (0.20, 0.10, 0.02), (0.0, 0.0, 0.01), mass=0.6)
    cup = CupConfig(seal=SealParams(max_swing_deg=0.0))
    assert pick(scene, (0.0, 0.0), cup).outcome == seal.HELD
    box(scene, (0.20, 0.10, 0.02), (0.0, 0.0, 0.01), mass=0.6)
    result = pick(scene, (0.08, 0.0), cup)
    assert result.outcome == seal.TORQUE
    assert result.values["bending_moment_nm"] > result.values["bending_limit_nm"]


def test_the_same_ring_probes_the_same_geometry(scene):
    box(scene, (0.10, 0.08, 0.04), (0.0, 0.0, 0.02))
    scene.settle(1.0)
    a = probe(scene, (0.01, 0.0), 0.01, 24)
    b = probe(scene, (0.01, 0.0), 0.01, 24)
    np.testing.assert_array_equal(a.ring_points, b.ring_points)
    assert (a.ring_bodies == 0).all() and a.centre_body == 0
    assert np.allclose(a.ring_points[:, 2], 0.04, atol=1e-4)


# -- pure functions on hand-made probes -------------------------------------------------------


def ring(heights, bodies, centre_body=0, radius=0.01):
    k = len(heights)
    xy = seal.ring_offsets(radius, k)
    pts = np.column_stack([xy, np.asarray(heights, float)])
    return RingProbe((0.0, 0.0), radius, pts, np.asarray(bodies), np.array([0, 0, heights[0]]), centre_body)


def test_bumpy_ring_on_one_object_fails_as_not_planar():
    heights = 0.05 + 0.003 * np.cos(2 * np.arange(24) * 2 * np.pi / 24)  # a saddle, 3 mm
    assert evaluate_seal(ring(heights, [0] * 24), SealParams()).outcome == seal.NOT_PLANAR


def test_ring_on_the_bin_is_no_object():
    result = evaluate_seal(ring([0.0] * 24, [seal.SCENERY] * 24, centre_body=seal.SCENERY), SealParams())
    assert result.outcome == seal.NO_OBJECT and result.target is None


def test_checks_run_in_order_gap_before_edge():
    bodies = [0] * 12 + [1] * 6 + [seal.SCENERY] * 6
    heights = [0.05] * 18 + [0.0] * 6
    assert evaluate_seal(ring(heights, bodies), SealParams()).outcome == seal.GAP


def test_wrench_limits():
    params = SealParams()
    n = np.array([0.0, 0.0, 1.0])
    ok = seal.check_wrench(np.array([0, 0, 5.0]), np.zeros(3), n, pull=15.0, radius_m=0.01, params=params)
    assert ok.resisted and ok.values["lip_compression_n"] == pytest.approx(10.0)
    heavy = seal.check_wrench(np.array([0, 0, 16.0]), np.zeros(3), n, pull=15.0, radius_m=0.01, params=params)
    assert heavy.outcome == seal.TOO_HEAVY
    shear = seal.check_wrench(
        np.array([6.0, 0, 5.0]), np.zeros(3), n, pull=15.0, radius_m=0.01, params=params
    )
    assert shear.outcome == seal.SHEAR  # 6 N > 0.5 * 10 N
    bend = seal.check_wrench(np.array([0, 0, 5.0]), np.array([0.11, 0, 0]), n, pull=15.0, radius_m=0.01,
                             params=params)  # fmt: skip
    assert bend.outcome == seal.TORQUE  # 0.11 N m > 10 N * 0.01 m


def test_swing_shortens_the_lever_up_to_the_limit():
    contact = np.zeros(3)
    com = np.array([0.05, 0.0, -0.03])
    swung, normal, deg = seal.swing(com, contact, np.array([0, 0, 1.0]), 30.0)
    assert deg == pytest.approx(30.0)
    assert math.degrees(math.acos(normal[2])) == pytest.approx(30.0)  # the face turns with the object
    assert swung[0] == pytest.approx(0.05 * math.cos(math.pi / 6) - 0.03 * math.sin(math.pi / 6))
    assert np.linalg.norm(swung) == pytest.approx(np.linalg.norm(com))
    below = seal.swing(np.array([0.0, 0.0, -0.03]), contact, np.array([0, 0, 1.0]), 30.0)
    assert below[2] == 0.0


def test_params_name_the_bad_value():
    with pytest.raises(ValueError, match="max_tilt_deg"):
        SealParams(max_tilt_deg=95)
    with pytest.raises(ValueError, match="compliance_m"):
        SealParams(compliance_m=0)
    with pytest.raises(ValueError, match="surface"):
        SealParams(surface="convex")


# -- the surface the rays land on -------------------------------------------------------------


def uv_sphere(path, radius: float, rings: int, segments: int):
    """A closed sphere mesh: ``rings`` bands of latitude, ``segments`` of longitude."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, f = np.meshgrid(theta, phi, indexing="ij")
    band = radius * np.column_stack(
        [(np.sin(t) * np.cos(f)).ravel(), (np.sin(t) * np.sin(f)).ravel(), np.cos(t).ravel()]
    )
    verts = [(0, 0, radius), *map(tuple, band), (0, 0, -radius)]
    at = lambda i, j: 1 + i * segments + j % segments  # noqa: E731
    faces = [(0, at(0, j), at(0, j + 1)) for j in range(segments)]
    for i in range(rings - 2):
        for j in range(segments):
            faces += [(at(i, j), at(i + 1, j), at(i + 1, j + 1)), (at(i, j), at(i + 1, j + 1), at(i, j + 1))]
    last = len(verts) - 1
    faces += [(at(rings - 2, j), last, at(rings - 2, j + 1)) for j in range(segments)]
    write_obj(path, np.asarray(verts, float), np.asarray(faces))
    return path


def test_the_lip_is_probed_on_the_rendered_mesh_not_its_convex_hull(scene, tmp_path):
    # A ball whose collision shape is a coarse hull (as V-HACD makes of a fruit) and whose
    # visual mesh is fine, held still above the floor so that both stay where they are put.
    r_ball = 0.04
    kind = ObjectKind("ball", 0.1, collision_mesh=uv_sphere(tmp_path / "hull.obj", r_ball, 6, 8),
                      visual_mesh=uv_sphere(tmp_path / "mesh.obj", r_ball, 96, 192))  # fmt: skip
    placed = scene.spawn(kind, np.array([0.0, 0.0, 0.06]), UPRIGHT)
    xy, r = (0.012, 0.007), 0.01
    # The rendered ball's ring, from the sphere's equation, and its distance from a plane.
    ring = np.asarray(xy) + seal.ring_offsets(r, 24)
    exact = np.column_stack([ring, 0.06 + np.sqrt(r_ball**2 - (ring**2).sum(axis=1))])
    _, _, exact_planarity = seal.fit_plane(exact)

    visual = probe(scene, xy, r, 24)
    assert (visual.ring_bodies == placed.index).all() and visual.centre_body == placed.index
    np.testing.assert_allclose(visual.ring_points[:, 2], exact[:, 2], atol=2e-4)
    assert seal.fit_plane(visual.ring_points)[2] == pytest.approx(exact_planarity, abs=1e-4)
    hull = probe(scene, xy, r, 24, surface="collision")
    assert (hull.ring_bodies == placed.index).all()
    assert seal.fit_plane(hull.ring_points)[2] > exact_planarity + 5e-4  # the hull's creases

    # The copies follow the scene: a moved object, a removed one, a reset world.
    p.resetBasePositionAndOrientation(
        placed.body, (0.1, 0.0, 0.06), UPRIGHT.tolist(), physicsClientId=scene.client
    )
    moved = probe(scene, (0.1, 0.0), r, 24)
    assert moved.centre_point[2] == pytest.approx(0.1, abs=2e-4) and moved.centre_body == placed.index
    scene.remove(placed.body)
    gone = probe(scene, (0.1, 0.0), r, 24)
    assert gone.centre_body == seal.SCENERY and gone.centre_point[2] == pytest.approx(0.0, abs=1e-4)
    scene.reset_world()
    again = box(scene, (0.10, 0.08, 0.04), (0.0, 0.0, 0.02))
    after_reset = probe(scene, (0.0, 0.0), r, 24)
    assert (after_reset.ring_bodies == again.index).all()
    np.testing.assert_allclose(after_reset.ring_points[:, 2], 0.04, atol=1e-4)


def test_a_scene_closes_its_rendered_surface(scene):
    rendered = scene.rendered_surface()
    assert p.isConnected(physicsClientId=rendered.client)
    scene.close()
    assert not p.isConnected(physicsClientId=rendered.client)
    assert scene.rendered_surface().client >= 0  # made again on the next use
