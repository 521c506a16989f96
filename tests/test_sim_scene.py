"""Camera, depth noise, catalogs and the random policy."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pybullet as p
import pytest

from helpers import cube_stl
from sim_collect.camera import camera_preset, d435_overhead, observe
from sim_collect.catalog import ObjectKind, Primitive, load_catalog, primitives_catalog
from sim_collect.errors import CatalogError
from sim_collect.noise import DepthNoise, apply_depth_noise
from sim_collect.policies import RandomPolicy, world_points
from sim_collect.scene import BinScene, SceneConfig, connect
from suction_data.episode.records import DepthImage, DepthUnit, Frame
from suction_data.errors import ConfigError


@pytest.fixture
def client():
    c = connect()
    yield c
    p.disconnect(physicsClientId=c)


def frame_of(scene: BinScene, depth_m: np.ndarray | None = None) -> Frame:
    r = scene.render()
    d = r.depth_m if depth_m is None else depth_m
    return Frame(
        r.rgb, DepthImage.from_metres(d, DepthUnit.METRES), scene.camera.intrinsics, scene.camera_pose
    )


def test_depth_deprojects_onto_the_surfaces_the_rays_hit(client):
    scene = BinScene(client, SceneConfig(objects=(8, 8)), primitives_catalog(), d435_overhead())
    scene.arrange(np.random.default_rng(0))
    xyz = world_points(frame_of(scene))
    eye = np.array(scene.camera_pose.translation)
    rng = np.random.default_rng(1)
    roi = scene.roi
    errors = []
    for _ in range(100):
        u, v = int(rng.integers(roi.u0 + 30, roi.u1 - 30)), int(rng.integers(roi.v0 + 20, roi.v1 - 20))
        hit = p.rayTest(eye.tolist(), (eye + 1.5 * (xyz[v, u] - eye)).tolist(), physicsClientId=client)[0]
        errors.append(np.linalg.norm(np.asarray(hit[3]) - xyz[v, u]))
    assert np.median(errors) < 0.002


def test_camera_preset_sees_the_bin_as_about_300_by_200_px(client):
    scene = BinScene(client, SceneConfig(), primitives_catalog(), camera_preset("d435-overhead"))
    assert 290 <= scene.roi.width <= 340 and 180 <= scene.roi.height <= 220
    assert scene.roi.inside(640, 480)


def test_impossible_cameras_fail_early():
    with pytest.raises(ConfigError, match="does not see the whole bin"):
        BinScene(-1, SceneConfig(), primitives_catalog(), replace(d435_overhead(), height_above_floor_m=0.45))
    with pytest.raises(ConfigError, match="at least 100 px"):
        BinScene(-1, SceneConfig(), primitives_catalog(), replace(d435_overhead(), height_above_floor_m=2.4,
                                                                   far_m=3.0))  # fmt: skip
    with pytest.raises(ConfigError, match="principal point"):
        replace(d435_overhead(), cx=900.0)
    with pytest.raises(ConfigError, match="clip range"):
        replace(d435_overhead(), far_m=1.0)


def test_depth_noise_grows_with_distance_and_drops_edges():
    rng = np.random.default_rng(0)
    depth = np.full((120, 160), 1.0, np.float32)
    depth[:, 80:] = 2.0
    depth[40:80, 20:60] = 0.9  # a box: its outline is an edge
    rgb = np.full((120, 160, 3), 128, np.uint8)
    rgb[100:, :] = 10  # a dark strip
    params = DepthNoise(speckle_dropout=0.0)
    noisy = apply_depth_noise(depth, rgb, 615.0, params, rng)
    near, far = noisy[:35, 5:75] - 1.0, noisy[:35, 85:155] - 2.0
    assert 2.5 < np.nanstd(far) / np.nanstd(near) < 5.5  # sigma ~ z^2
    assert np.isnan(noisy[38:42, 20:60]).mean() > 0.3  # the box outline
    assert np.isnan(noisy[10:30, 30:50]).mean() == 0.0  # flat, bright, away from edges
    assert np.isnan(noisy[105:, 5:75]).mean() > 0.3  # dark
    again = apply_depth_noise(depth, rgb, 615.0, params, np.random.default_rng(0))
    np.testing.assert_array_equal(noisy, again)


def test_noisy_preset_draws_fresh_noise_per_frame(client):
    scene = BinScene(
        client, SceneConfig(objects=(4, 4)), primitives_catalog(), camera_preset("d435-overhead-noisy")
    )
    scene.arrange(np.random.default_rng(0))
    clean = scene.render()
    rng = np.random.default_rng(3)
    a, b = observe(clean, scene.camera, rng), observe(clean, scene.camera, rng)
    assert np.isnan(a).any() and not np.array_equal(a, b, equal_nan=True)
    assert np.array_equal(observe(clean, d435_overhead(), rng), clean.depth_m, equal_nan=True)


def test_random_policy_picks_object_pixels_from_depth(client):
    scene = BinScene(client, SceneConfig(), primitives_catalog(), d435_overhead())
    scene.reset_world()
    policy = RandomPolicy()
    rng = np.random.default_rng(0)
    assert policy(frame_of(scene), scene.roi, rng) is None  # an empty bin
    kind = ObjectKind("slab", 0.2, primitive=Primitive("box", (0.10, 0.08, 0.03)))
    placed = scene.spawn(kind, np.array([0.05, 0.03, 0.015]), np.array([0, 0, 0, 1.0]))
    scene.settle(0.5)
    rendered = scene.render()
    frame = frame_of(scene)
    for _ in range(50):
        action = policy(frame, scene.roi, rng)
        u, v = action.pixel
        assert rendered.body_ids[v, u] == placed.body
        assert action.point[2] == pytest.approx(1.10 - 0.03, abs=0.003)
        assert action.normal[2] < -0.95


def test_folder_catalog_with_masses_scales_and_a_cache(tmp_path):
    folder = tmp_path / "lab"
    folder.mkdir()
    cube_stl(folder / "block.stl", 50.0)  # millimetres
    (folder / "catalog.json").write_text(
        json.dumps({"objects": {"block.stl": {"mass": 0.33, "scale": 0.001}}})
    )
    cache = tmp_path / "cache"
    catalog = load_catalog(folder, cache_dir=cache)
    (kind,) = catalog.kinds
    assert kind.name == "block" and kind.mass_kg == 0.33
    assert kind.collision_mesh is not None and kind.collision_mesh.is_relative_to(cache)
    first = kind.collision_mesh.stat().st_mtime_ns
    assert load_catalog(folder, cache_dir=cache).kinds[0].collision_mesh.stat().st_mtime_ns == first


def test_bad_catalogs_fail_with_a_clear_message(tmp_path):
    with pytest.raises(CatalogError, match="unknown object catalog 'nothing'"):
        load_catalog("nothing")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "thing.stl").write_bytes(b"\x00" * 90)
    with pytest.raises(CatalogError, match="broken mesh"):
        load_catalog(tmp_path / "broken", cache_dir=tmp_path / "c")
    (tmp_path / "mm").mkdir()
    cube_stl(tmp_path / "mm" / "big.stl", 50.0)
    with pytest.raises(CatalogError, match="millimetres"):
        load_catalog(tmp_path / "mm", cache_dir=tmp_path / "c")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CatalogError, match=r"no \.urdf"):
        load_catalog(tmp_path / "empty")
    for bad in ({"defaults": [1]}, {"objects": {"big.stl": 0.3}}, {"objects": ["big.stl"]}):
        (tmp_path / "mm" / "catalog.json").write_text(json.dumps(bad))
        with pytest.raises(CatalogError, match="must be objects of options"):
            load_catalog(tmp_path / "mm", cache_dir=tmp_path / "c")


def test_builtin_catalogs_have_enough_kinds():
    assert len(load_catalog("primitives").kinds) >= 10
    assert len(load_catalog("primitives-unseen").kinds) >= 5
    from sim_collect.catalog import YCB_SEEN, YCB_UNSEEN

    assert len(YCB_SEEN) >= 10 and len(YCB_UNSEEN) >= 5 and not set(YCB_SEEN) & set(YCB_UNSEEN)


def test_random_policy_explores_anywhere_when_asked() -> None:
    import numpy as np

    from sim_collect.policies import RandomPolicy
    from suction_data.episode import DepthImage, Frame
    from suction_data.geometry import PixelBox
    from suction_data.synthetic import BIN_BOX, EXTRINSICS, INTRINSICS, synthetic_scene

    rgb, depth, ids = synthetic_scene(np.random.default_rng(1))
    frame = Frame(rgb, DepthImage.from_metres(depth), INTRINSICS, EXTRINSICS, 0)
    roi = PixelBox(*BIN_BOX)
    rng = np.random.default_rng(0)
    policy = RandomPolicy(floor_z=None, anywhere=1.0)
    floor_hits = sum(ids[a.pixel[1], a.pixel[0]] == 0 for a in (policy(frame, roi, rng) for _ in range(200)))
    assert floor_hits > 20  # the bin floor is drawn too
    on_objects = RandomPolicy(floor_z=None)
    assert all(ids[a.pixel[1], a.pixel[0]] > 0 for a in (on_objects(frame, roi, rng) for _ in range(50)))
