"""What the surface the lip is probed on changes: the seal and static checks on the objects as the
camera renders them (``SealParams.surface = "visual"``, the default) against their collision
shapes (``"collision"``: a mesh object's convex decomposition), at the same points of the same
settled bins.

    .venv/bin/python benchmarks/experiments/seal_surface.py [--objects seen unseen] [--scenes 4] [--step 4] [--seed 0]

Each scene is a collector's arrangement (``BinScene.arrange``, seed ``seed + scene``), rendered
once; every ``step``-th pixel of the bin's region that shows an object is checked both ways
(no lift, so the scene stays as it is). Prints Markdown: per object set, how far each surface
lies from the rendered depth (one ray straight down at every such pixel: does it hit the object
the camera saw there, and how far above or below the depth's point); how often each outcome
turns into each other one; and per object the share of points that hold and that fail as
``not_planar`` on each surface, with the ring's median distance from its plane.
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from dataclasses import replace

import numpy as np

from sim_collect import seal
from sim_collect.camera import d435_overhead
from sim_collect.catalog import load_catalog
from sim_collect.cup import CupConfig, static_check
from sim_collect.policies import world_points
from sim_collect.scene import BinScene, SceneConfig, connect
from suction_data.episode.records import DepthImage, DepthUnit, Frame

SURFACES = ("collision", "visual")


def depth_agreement(
    scene: BinScene, xyz: np.ndarray, body_ids: np.ndarray, step: int
) -> dict[str, np.ndarray]:
    """Per surface, at every ``step``-th object pixel of the region: the height of a ray's hit
    above the rendered depth's point (mm; NaN where the ray hit another body than the camera saw)."""
    import pybullet as p

    roi = scene.roi
    vv, uu = np.mgrid[roi.v0 : roi.v1 : step, roi.u0 : roi.u1 : step]
    points, ids = xyz[vv, uu].reshape(-1, 3), body_ids[vv, uu].ravel()
    seen = np.isin(ids, list(scene.objects)) & np.isfinite(points).all(axis=1)
    points, ids = points[seen], ids[seen]
    index = np.array([scene.objects[int(i)].index for i in ids])
    rendered = scene.rendered_surface()
    out = {}
    for surface, client, label in (("collision", scene.client, scene.label),
                                   ("visual", rendered.client, rendered.label)):  # fmt: skip
        starts = np.column_stack([points[:, :2], np.full(len(points), scene.rim_z + 0.5)])
        ends = np.column_stack([points[:, :2], np.full(len(points), -0.005)])
        hits = []
        for i in range(0, len(points), 1000):  # pybullet's batch limit is a few thousand rays
            hits += p.rayTestBatch(
                starts[i : i + 1000].tolist(), ends[i : i + 1000].tolist(), physicsClientId=client
            )
        z = np.array([h[3][2] for h in hits])
        same = np.array([label(h[0]) for h in hits]) == index
        out[surface] = np.where(same, (z - points[:, 2]) * 1000, np.nan)
    return out


def check_scene(
    scene: BinScene, step: int
) -> tuple[list[tuple[str, dict[str, str], dict[str, float]]], dict[str, np.ndarray]]:
    """(object kind, outcome per surface, ring planarity in mm per surface) at each checked pixel,
    and ``depth_agreement`` at the same pixels."""
    rendered = scene.render()
    camera = scene.camera
    frame = Frame(rendered.rgb, DepthImage.from_metres(rendered.depth_m, DepthUnit.METRES),
                  camera.intrinsics, scene.camera_pose)  # fmt: skip
    xyz = world_points(frame)
    agreement = depth_agreement(scene, xyz, rendered.body_ids, step)
    cups = {s: CupConfig(seal=replace(seal.SealParams(), surface=s)) for s in SURFACES}
    roi = scene.roi
    rows = []
    for v in range(roi.v0, roi.v1, step):
        for u in range(roi.u0, roi.u1, step):
            placed = scene.objects.get(int(rendered.body_ids[v, u]))
            if placed is None or not np.isfinite(xyz[v, u]).all():
                continue
            xy = (float(xyz[v, u, 0]), float(xyz[v, u, 1]))
            checks = {s: static_check(scene, xy, cup) for s, cup in cups.items()}
            rows.append((
                placed.kind.name,
                {s: c.outcome for s, c in checks.items()},
                {s: c.values.get("planarity_m", np.nan) * 1000 for s, c in checks.items()},
            ))  # fmt: skip
    return rows, agreement


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["seen", "unseen"])
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--step", type=int, default=4, help="check every STEP-th pixel, both ways")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    client = connect()
    for name in args.objects:
        scene = BinScene(client, SceneConfig(), load_catalog(name), d435_overhead())
        rows, heights = [], defaultdict(list)
        for i in range(args.scenes):
            scene.arrange(np.random.default_rng(args.seed + i))
            scene_rows, agreement = check_scene(scene, args.step)
            rows += scene_rows
            for surface, dz in agreement.items():
                heights[surface].append(dz)
        scene.close()
        print(f"\n### {name}: the surfaces against the rendered depth\n")
        print("| surface | rays | hit the object the camera saw | height above the depth's point, median (mm) | "
              "median / 90th percentile of its size (mm) | more than 3 mm off |")  # fmt: skip
        print("|---|---|---|---|---|---|")
        for surface in SURFACES:
            dz = np.concatenate(heights[surface])
            ok = dz[np.isfinite(dz)]
            size = np.abs(ok)
            print(f"| {surface} | {len(dz)} | {len(ok) / len(dz):.1%} | {np.median(ok):+.2f} | "
                  f"{np.median(size):.2f} / {np.percentile(size, 90):.2f} | {np.mean(size > 3):.1%} |")  # fmt: skip
        flips = Counter((o["collision"], o["visual"]) for _, o, _ in rows)
        outcomes = sorted({o for pair in flips for o in pair})
        print(f"\n### {name}: the seal and static checks at {len(rows)} points in {args.scenes} scenes\n")
        print("Rows: the outcome on the collision shapes; columns: on the rendered surface.\n")
        print("| collision \\ visual | " + " | ".join(outcomes) + " |")
        print("|---|" + "---|" * len(outcomes))
        for a in outcomes:
            print(f"| {a} | " + " | ".join(str(flips.get((a, b), 0)) for b in outcomes) + " |")
        by_kind: dict[str, list] = defaultdict(list)
        for kind, o, planarity in rows:
            by_kind[kind].append((o, planarity))
        print("\n| object | points | held, collision | held, visual | not_planar, collision | "
              "not_planar, visual | ring planarity median (mm), collision / visual |")  # fmt: skip
        print("|---|---|---|---|---|---|---|")
        for kind in sorted(by_kind):
            got = by_kind[kind]
            share = {
                (s, out): np.mean([o[s] == out for o, _ in got])
                for s in SURFACES
                for out in (seal.HELD, seal.NOT_PLANAR)
            }
            med = {s: np.nanmedian([pl[s] for _, pl in got]) for s in SURFACES}
            print(f"| {kind} | {len(got)} | {share['collision', seal.HELD]:.1%} | {share['visual', seal.HELD]:.1%} | "
                  f"{share['collision', seal.NOT_PLANAR]:.1%} | {share['visual', seal.NOT_PLANAR]:.1%} | "
                  f"{med['collision']:.2f} / {med['visual']:.2f} |")  # fmt: skip
        held = {s: np.mean([o[s] == seal.HELD for _, o, _ in rows]) for s in SURFACES}
        print(
            f"\nAll points: held {held['collision']:.1%} on the collision shapes, {held['visual']:.1%} rendered."
        )


if __name__ == "__main__":
    main()
