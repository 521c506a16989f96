"""Probes: the simulator's verdict at many pixels of a frame, without a pick.

A pick runs the seal and static wrench checks before its lift (``cup.static_checks``); they need
nothing but the scene, so in simulation they can be run at every pixel one likes without moving
anything, as Dex-Net and SuctionNet label their data analytically. A probe at pixel (u, v) goes
where a pick chosen there would: the frame's depth (as the camera saw it, noise included) gives the
3D point, the cup comes down straight at its x, y. The verdict is ``held`` where the checks pass,
else the first check that fails; the lift is not simulated, so a probe never reads ``dropped``.

Probes are simulation's privileged labels, not the paper's self-supervision: they are recorded on a
channel of their own (``/sim/probes``) and become dataset rows marked ``label_source = probe``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_collect.cup import CupConfig, static_checks
from sim_collect.policies import RandomPolicy
from sim_collect.scene import BinScene
from suction_data.episode.records import Frame, PickAction, Probes
from suction_data.errors import ConfigError
from suction_data.geometry import PixelBox
from suction_data.surface import pick_point, surface_normal

#: The spawn key's second element of an episode's probe generator: a stream apart from the
#: episode's own (``collector.episode_rng``), so probing changes no pick, arrangement or noise.
PROBE_STREAM = 1


@dataclass(frozen=True)
class ProbeConfig:
    """How many pixels of each frame a collection probes, and where."""

    #: Pixels probed per frame; 0: no probes.
    points: int = 0
    #: Share of them drawn among the object pixels the ``random`` policy sees (depth alone); the
    #: rest anywhere in the bin, floor and walls included, so that a network sees those fail.
    on_objects: float = 0.75

    def __post_init__(self) -> None:
        if not 0 <= self.points <= 10_000:
            raise ConfigError(f"probe points must be 0..10000 per frame, got {self.points}")
        if not 0 <= self.on_objects <= 1:
            raise ConfigError(f"probe on_objects must be in [0, 1], got {self.on_objects}")


def probe_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator that draws episode ``episode``'s probe pixels."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(episode, PROBE_STREAM)))


def draw_pixels(frame: Frame, roi: PixelBox, n: int, on_objects: float, rng: np.random.Generator) -> np.ndarray:
    """(n', 2) distinct (u, v), n' <= n: ``on_objects`` of them among the object pixels, the rest
    among the bin's pixels with a depth reading; fewer where the frame has fewer."""
    known = np.isfinite(frame.depth.metres()[roi.v0 : roi.v1, roi.u0 : roi.u1])
    objects = RandomPolicy().candidates(frame, roi)
    k = min(round(n * on_objects), len(objects))
    chosen = objects[rng.choice(len(objects), k, replace=False)] if k else np.zeros((0, 2), np.int64)
    known[chosen[:, 1] - roi.v0, chosen[:, 0] - roi.u0] = False
    vs, us = np.nonzero(known)
    m = min(n - k, len(vs))
    pick = rng.choice(len(vs), m, replace=False) if m else np.zeros(0, np.int64)
    others = np.stack([us[pick] + roi.u0, vs[pick] + roi.v0], axis=1)
    return np.concatenate([chosen, others]).astype(np.int64)


def probe_pixels(scene: BinScene, cup: CupConfig, frame: Frame, pixels: np.ndarray) -> Probes:
    """The checks at each pixel, as a pick there would meet them; pixels without depth around them
    (no 3D point) are left out."""
    depth, k, m = frame.depth.metres(), frame.intrinsics, frame.extrinsics.matrix
    kept, xys = [], []
    for u, v in np.asarray(pixels).reshape(-1, 2):
        point = pick_point(depth, k, int(u), int(v), half=1)
        if point is None:
            continue
        world = m @ np.array([*point, 1.0])
        kept.append((int(u), int(v)))
        xys.append(world[:2])
    if not kept:
        return Probes(np.zeros((0, 2), np.int64), ())
    checks = static_checks(scene, np.asarray(xys), cup)
    return Probes(np.asarray(kept, np.int64), tuple(c.outcome for c in checks))


class ProbeOracle:
    """Probe-only collection's picker: a pixel drawn among those the frame's probes passed, so that
    each pick empties the bin by one object and the probed frames run from a full bin down to its
    last object. ``None`` (the episode ends) when no probe passed. The picks are an oracle's, not a
    policy's: their rows are labelled like any pick, but no detector chose them."""

    name = "probe-oracle"
    uses_probes = True

    def __call__(
        self, frame: Frame, roi: PixelBox, rng: np.random.Generator, probes: Probes | None = None
    ) -> PickAction | None:
        if probes is None:
            raise ConfigError("the probe-oracle policy needs probes: collect with --probe-points N")
        good = np.flatnonzero(probes.passed)
        if not len(good):
            return None
        u, v = (int(x) for x in probes.pixels[good[int(rng.integers(len(good)))]])
        depth = frame.depth.metres()
        point = pick_point(depth, frame.intrinsics, u, v, half=1)
        assert point is not None  # a probed pixel has one
        return PickAction(pixel=(u, v), point=point, normal=surface_normal(depth, frame.intrinsics, u, v),
                          policy=self.name)  # fmt: skip


__all__ = ["PROBE_STREAM", "ProbeConfig", "ProbeOracle", "draw_pixels", "probe_pixels", "probe_rng"]
