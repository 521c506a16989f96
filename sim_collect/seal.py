"""The suction seal and wrench model: does a cup pressed here hold this object?

Pure functions over ray-cast results, so every case can be built by hand in a test. The model
is re-derived from two papers (see ``docs/suction-model.md``):

- Dex-Net 3.0 (Mahler et al., ICRA 2018) models the cup as a compliant ring that must conform
  to the surface to seal, and a sealed contact as a set of wrenches the vacuum and the ring's
  friction and stiffness can resist;
- SuctionNet-1Billion (Cao et al., RA-L 2021) scores a suction point by how well the cup's
  contact ring fits the surface (seal) and whether the cup can resist gravity's wrench about the
  contact (wrench).

Here the ring is probed with rays straight down along the cup's lip. The seal holds when the
whole ring lands on one object, lies within ``planarity_tol_m`` of a plane, and that plane
faces the cup within ``max_tilt_deg``. The vacuum then pulls with ``force = vacuum * area``;
the load (weight plus lift acceleration, or the measured constraint force during the lift)
must not exceed that pull, its shear must stay within the friction of the compressed lip, and
its moment about the contact within what the lip ring can push back.

The checks run in a fixed order and the first that fails names the outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from suction_data.errors import ConfigError

#: Body labels in a ``RingProbe``: objects are >= 0.
SCENERY = -1  # the bin, the floor: anything that is not an object
NOTHING = -2  # the ray hit nothing

# Outcomes, in the order the checks run.
HELD = "held"
NO_OBJECT = "no_object"
SMALL_OBJECT = "small_object"
GAP = "gap"
EDGE = "edge"
TILT = "tilt"
NOT_PLANAR = "not_planar"
TOO_HEAVY = "too_heavy"
SHEAR = "shear"
TORQUE = "torque"
DROPPED = "dropped"
SEAL_CHECKS = (NO_OBJECT, SMALL_OBJECT, GAP, EDGE, TILT, NOT_PLANAR)
WRENCH_CHECKS = (TOO_HEAVY, SHEAR, TORQUE)
OUTCOMES = (HELD, *SEAL_CHECKS, *WRENCH_CHECKS, DROPPED)

GRAVITY = 9.81


#: What the lip's rays may hit (``SealParams.surface``).
SURFACES = ("visual", "collision")


@dataclass(frozen=True)
class SealParams:
    """Every threshold of the seal and wrench model (SI units; see ``docs/suction-model.md``)."""

    #: Rays cast around the lip; the lip is probed every ``pi * diameter / ring_samples``.
    ring_samples: int = 24
    #: What the rays hit: ``"visual"``, each object as the camera renders it (a mesh object's
    #: full mesh; ``surface.py``), or ``"collision"``, its collision shapes (a mesh object's convex
    #: decomposition, whose facets' creases read as non-planarity that no camera sees; the
    #: simulator's only surface before the option).
    surface: str = "visual"
    #: How far the lip can be pushed in beyond its first contact (bellows stroke). Surfaces of
    #: other bodies within this band touch the lip; anything further below leaves it open.
    compliance_m: float = 0.008
    #: Largest distance of a ring point from the best-fit plane through the ring that the lip
    #: can still conform to (Dex-Net's ring deformation, SuctionNet's seal score).
    planarity_tol_m: float = 0.0015
    #: Largest angle between the surface normal and the approach axis the cup can seal at
    #: (a bellows cup's angle compensation).
    max_tilt_deg: float = 40.0
    #: Fraction of the cup's outer footprint that the vacuum acts on (the lip has a width).
    effective_area_fraction: float = 0.8
    #: Friction coefficient between the compressed lip and the object.
    friction: float = 0.5
    #: How far the bellows lets a held object swing towards hanging below the cup before it
    #: stiffens (an object gripped off its centre of mass tilts, shortening gravity's lever).
    max_swing_deg: float = 30.0
    #: Consecutive physics steps a measured wrench must exceed the limits for during the lift
    #: before the seal breaks (one step is 1/240 s; a shorter spike is absorbed by the bellows).
    break_steps: int = 3

    def __post_init__(self) -> None:
        if self.surface not in SURFACES:
            raise ConfigError(f"seal surface must be 'visual' or 'collision', got {self.surface!r}")
        if self.ring_samples < 8:
            raise ConfigError(f"ring_samples must be at least 8, got {self.ring_samples}")
        positive = ("compliance_m", "planarity_tol_m", "friction")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"seal parameter {name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.max_swing_deg < 90:
            raise ConfigError(f"max_swing_deg must be in [0, 90), got {self.max_swing_deg}")
        if not 0 < self.max_tilt_deg < 90:
            raise ConfigError(f"max_tilt_deg must be in (0, 90), got {self.max_tilt_deg}")
        if not 0 < self.effective_area_fraction <= 1:
            raise ConfigError(
                f"effective_area_fraction must be in (0, 1], got {self.effective_area_fraction}"
            )
        if self.break_steps < 1:
            raise ConfigError(f"break_steps must be at least 1, got {self.break_steps}")


def vacuum_force(diameter_m: float, vacuum_kpa: float, params: SealParams) -> float:
    """Pull of a sealed cup, newtons: pressure difference times the effective area."""
    return vacuum_kpa * 1e3 * math.pi * (diameter_m / 2) ** 2 * params.effective_area_fraction


def ring_offsets(radius_m: float, samples: int) -> np.ndarray:
    """``(samples, 2)`` xy offsets of the lip around the cup axis, starting on +x."""
    phi = np.arange(samples) * (2 * np.pi / samples)
    return radius_m * np.stack([np.cos(phi), np.sin(phi)], axis=1)


@dataclass(frozen=True, eq=False)
class RingProbe:
    """Rays cast straight down along the cup's axis and lip.

    ``ring_points`` ``(K, 3)`` are the first hits (world, NaN where nothing was hit) and
    ``ring_bodies`` ``(K,)`` what they hit: an object index >= 0, ``SCENERY`` or ``NOTHING``.
    ``centre_point`` and ``centre_body`` are the same for the ray along the axis.
    """

    axis_xy: tuple[float, float]
    radius_m: float
    ring_points: np.ndarray
    ring_bodies: np.ndarray
    centre_point: np.ndarray
    centre_body: int


@dataclass(frozen=True)
class SealResult:
    """The seal check's verdict: ``outcome`` is ``held`` (sealed) or the failed check's name."""

    outcome: str
    target: int | None
    point: tuple[float, float, float] | None = None
    normal: tuple[float, float, float] | None = None
    values: dict[str, float] = field(default_factory=dict)

    @property
    def sealed(self) -> bool:
        return self.outcome == HELD


def _target(probe: RingProbe, touching: np.ndarray) -> int | None:
    if probe.centre_body >= 0:
        return probe.centre_body
    # The axis falls between objects (or off one): judge the object most of the lip lands on.
    bodies = probe.ring_bodies[touching & (probe.ring_bodies >= 0)]
    if bodies.size == 0:
        return None
    ids, counts = np.unique(bodies, return_counts=True)
    return int(ids[np.argmax(counts)])  # ties: the lowest index, deterministically


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane: (centroid, unit normal with +z up, largest |distance| of a point)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c)
    n = vt[2]
    if n[2] < 0:
        n = -n
    return c, n, float(np.abs((points - c) @ n).max())


def evaluate_seal(probe: RingProbe, params: SealParams) -> SealResult:
    """Run the seal checks (no_object, small_object, gap, edge, tilt, not_planar) in order."""
    bodies = probe.ring_bodies
    hit = bodies != NOTHING
    heights = np.where(hit, probe.ring_points[:, 2], -np.inf)
    first_contact = float(heights.max()) if hit.any() else -math.inf
    touching = hit & (heights >= first_contact - params.compliance_m)
    values: dict[str, float] = {"ring_samples": float(len(bodies))}
    target = _target(probe, touching)
    if target is None:
        return SealResult(NO_OBJECT, None, values=values)
    on_target = bodies == target
    values["ring_on_object"] = float(on_target.mean())
    if not on_target.any():
        return SealResult(SMALL_OBJECT, target, values=values)
    others = touching & ~on_target & (bodies >= 0)
    values["ring_on_other_objects"] = float(others.mean())
    if others.any():
        return SealResult(GAP, target, values=values)
    if not on_target.all():
        below = heights[~on_target]
        values["ring_drop_m"] = float(first_contact - below.max()) if np.isfinite(below).any() else math.inf
        values["ring_drop_m"] = min(values["ring_drop_m"], 10.0)
        return SealResult(EDGE, target, values=values)
    centre, normal, residual = fit_plane(probe.ring_points)
    tilt = math.degrees(math.acos(min(1.0, float(normal[2]))))
    values.update(tilt_deg=tilt, planarity_m=residual, ring_span_m=float(np.ptp(probe.ring_points[:, 2])))
    point = (float(probe.axis_xy[0]), float(probe.axis_xy[1]), float(centre[2]))
    n = (float(normal[0]), float(normal[1]), float(normal[2]))
    if tilt > params.max_tilt_deg:
        return SealResult(TILT, target, point, n, values)
    if residual > params.planarity_tol_m:
        return SealResult(NOT_PLANAR, target, point, n, values)
    return SealResult(HELD, target, point, n, values)


@dataclass(frozen=True)
class WrenchResult:
    """The wrench check's verdict and the numbers behind it (N, N m)."""

    outcome: str
    values: dict[str, float]

    @property
    def resisted(self) -> bool:
        return self.outcome == HELD


def check_wrench(
    force: np.ndarray, moment: np.ndarray, normal: np.ndarray, *, pull: float, radius_m: float,
    params: SealParams,
) -> WrenchResult:  # fmt: skip
    """Can the sealed cup apply ``force`` and ``moment`` (about the contact point, world frame)
    to the object? ``normal`` is the contact normal pointing from the object into the cup.

    The vacuum pulls the object against the lip with ``pull``. What the load does not use of it
    presses the lip ring onto the surface (``compression``); friction of that ring resists shear
    and twist, and shifting it to one side of the ring resists bending, at most
    ``compression * radius``.
    """
    n = normal / np.linalg.norm(normal)
    f_n = float(force @ n)
    f_t = float(np.linalg.norm(force - f_n * n))
    m_n = float(moment @ n)
    m_b = float(np.linalg.norm(moment - m_n * n))
    compression = pull - f_n
    values = {
        "vacuum_force_n": pull, "normal_load_n": f_n, "shear_load_n": f_t,
        "bending_moment_nm": m_b, "torsion_nm": abs(m_n), "lip_compression_n": compression,
        "bending_limit_nm": max(compression, 0.0) * radius_m,
    }  # fmt: skip
    if compression <= 0:
        return WrenchResult(TOO_HEAVY, values)
    if f_t > params.friction * compression:
        return WrenchResult(SHEAR, values)
    if m_b > compression * radius_m or abs(m_n) > params.friction * compression * radius_m:
        return WrenchResult(TORQUE, values)
    return WrenchResult(HELD, values)


def swing(com: np.ndarray, contact: np.ndarray, normal: np.ndarray, max_swing_deg: float
          ) -> tuple[np.ndarray, np.ndarray, float]:  # fmt: skip
    """Where the centre of mass and the contact normal end up when the bellows lets the object
    swing about the contact towards hanging straight below it, by at most ``max_swing_deg``.
    Returns ``(com, normal, swing_deg)``."""
    r = com - contact
    axis = np.cross(r, np.array([0.0, 0.0, -1.0]))
    s = float(np.linalg.norm(axis))
    if s < 1e-9:
        return com, normal, 0.0
    axis /= s
    to_hang = math.atan2(math.hypot(r[0], r[1]), -r[2])  # angle of r from straight down
    phi = min(math.radians(max_swing_deg), to_hang)

    def rotate(v: np.ndarray) -> np.ndarray:
        return v * math.cos(phi) + np.cross(axis, v) * math.sin(phi) + axis * (axis @ v) * (1 - math.cos(phi))

    return contact + rotate(r), rotate(normal), math.degrees(phi)


def static_load(
    mass_kg: float, com: np.ndarray, contact: np.ndarray, lift_acceleration: float
) -> tuple[np.ndarray, np.ndarray]:
    """Force and moment (about ``contact``) the cup must apply to lift the object at rest with
    the given upward acceleration: the weight, scaled up by the acceleration, at the centre of mass."""
    force = np.array([0.0, 0.0, mass_kg * (GRAVITY + lift_acceleration)])
    return force, np.cross(com - contact, force)
