"""The suction cup and its vacuum sensor in the scene: probe, seal, attach, lift, hold.

The cup floats: it moves only straight down and up, as in the paper. Going down, it stops at
the first contact of its lip; the seal model (``seal.py``) decides from ray casts along the lip
whether it seals. A cup that does not seal does not disturb the objects. A sealed cup is
checked against the static load (with the swing its bellows allows), then attached to the
object by a ball joint at the contact point (the bellows) and lifted out of the bin; during the
lift and the hold the joint's measured force (weight, inertia, and whatever the neighbours
press or snag) must stay within the seal's pull and friction limits, or the seal breaks and
the object drops. The vacuum sensor reads ``held`` only
for an object still attached after the hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_collect import seal
from sim_collect.scene import BinScene
from sim_collect.seal import RingProbe, SealParams
from suction_data.episode.records import SuctionCup
from suction_data.errors import ConfigError


@dataclass(frozen=True)
class CupConfig:
    """The cup, its vacuum, its motion and its seal model."""

    diameter_mm: float = 20.0
    #: Gauge vacuum the pump holds when sealed, kPa.
    vacuum_kpa: float = 60.0
    seal: SealParams = field(default_factory=SealParams)
    #: The lift ends this far above the bin's rim.
    lift_clearance_m: float = 0.15
    lift_speed_m_s: float = 0.6
    lift_acceleration_m_s2: float = 2.0
    #: Time the object hangs on the cup at the top before the sensor is read.
    hold_s: float = 0.3
    #: Time of the moves the simulation skips (over the bin and down to contact), added to the
    #: clock so that stamps look like a robot's.
    approach_s: float = 1.0

    def __post_init__(self) -> None:
        if not (0 < self.diameter_mm <= 200 and 0 < self.vacuum_kpa <= 101.3):
            raise ConfigError(
                f"cup diameter must be in (0, 200] mm and vacuum in (0, 101.3] kPa, got "
                f"{self.diameter_mm} mm, {self.vacuum_kpa} kPa"
            )
        for name in ("lift_clearance_m", "lift_speed_m_s", "lift_acceleration_m_s2"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"cup {name} must be positive, got {getattr(self, name)}")
        if self.hold_s < 0 or self.approach_s < 0:
            raise ConfigError("cup hold_s and approach_s must not be negative")

    @property
    def radius_m(self) -> float:
        return self.diameter_mm / 2000.0

    @property
    def pull_n(self) -> float:
        return seal.vacuum_force(self.diameter_mm / 1000.0, self.vacuum_kpa, self.seal)

    def record(self) -> SuctionCup:
        return SuctionCup(self.diameter_mm, self.vacuum_kpa)


@dataclass(frozen=True)
class PickResult:
    """What happened: ``outcome`` (``held`` or the failed check), the object, the numbers."""

    outcome: str
    object_index: int | None
    object_name: str | None
    values: dict[str, float]
    #: The sensor: gauge vacuum after the hold, kPa (near zero when nothing is held).
    pressure_kpa: float

    @property
    def held(self) -> bool:
        return self.outcome == seal.HELD


#: Rays per ``rayTestBatch`` call: pybullet's batch limit is 16,384.
RAY_BATCH = 16_000


def probe(
    scene: BinScene, xy: tuple[float, float], radius_m: float, samples: int, surface: str = "visual"
) -> RingProbe:
    """Cast rays straight down along the cup's axis and lip from above the bin, onto the objects
    as rendered (``surface="visual"``) or onto their collision shapes (``"collision"``)."""
    return probe_many(scene, np.asarray([xy], np.float64), radius_m, samples, surface)[0]


def probe_many(
    scene: BinScene, xys: np.ndarray, radius_m: float, samples: int, surface: str = "visual"
) -> list[RingProbe]:
    """``probe`` at each of ``xys`` (N, 2), in as few ray batches as pybullet allows: the scene is
    synchronised once for all of them."""
    import pybullet as p

    if surface not in seal.SURFACES:
        raise ConfigError(f"seal surface must be 'visual' or 'collision', got {surface!r}")
    if surface == "visual":
        rendered = scene.rendered_surface()
        client, label = rendered.client, rendered.label
    else:
        client, label = scene.client, scene.label
    xys = np.asarray(xys, np.float64).reshape(-1, 2)
    per = samples + 1
    offsets = np.concatenate([np.zeros((1, 2)), seal.ring_offsets(radius_m, samples)])
    grid = np.zeros((len(xys), per, 3))
    grid[:, :, :2] = xys[:, None, :] + offsets[None]
    starts = grid.reshape(-1, 3)
    ends = starts.copy()
    starts[:, 2] = scene.rim_z + 0.5
    ends[:, 2] = -0.005
    hits = []
    for i in range(0, len(starts), RAY_BATCH):
        hits += p.rayTestBatch(starts[i : i + RAY_BATCH].tolist(), ends[i : i + RAY_BATCH].tolist(),
                               numThreads=1, physicsClientId=client)  # fmt: skip
    labels = np.array([label(h[0]) for h in hits], dtype=np.int64).reshape(len(xys), per)
    points = np.array([h[3] if h[0] >= 0 else (math.nan,) * 3 for h in hits], np.float64).reshape(len(xys), per, 3)
    return [
        RingProbe(axis_xy=(float(x), float(y)), radius_m=radius_m, ring_points=points[j, 1:],
                  ring_bodies=labels[j, 1:], centre_point=points[j, 0], centre_body=int(labels[j, 0]))
        for j, (x, y) in enumerate(xys)
    ]  # fmt: skip


def _lift_profile(distance: float, speed: float, accel: float, dt: float) -> np.ndarray:
    """Heights above the start, one per physics step, of a trapezoidal velocity profile."""
    t_acc = speed / accel
    if accel * t_acc * t_acc > distance:  # never reaches full speed
        t_acc = math.sqrt(distance / accel)
        speed = accel * t_acc
    t_total = 2 * t_acc + (distance - accel * t_acc * t_acc) / speed
    t = np.arange(1, math.ceil(t_total / dt) + 1) * dt
    t = np.minimum(t, t_total)
    up = 0.5 * accel * np.minimum(t, t_acc) ** 2
    cruise = speed * np.clip(t - t_acc, 0, t_total - 2 * t_acc)
    t_dec = np.clip(t - (t_total - t_acc), 0, t_acc)
    down = speed * t_dec - 0.5 * accel * t_dec**2
    return up + cruise + down


@dataclass(frozen=True)
class StaticCheck:
    """The checks that need no lift: the seal, then the wrench of the object at rest."""

    outcome: str
    object_index: int | None
    object_name: str | None
    values: dict[str, float]
    contact: np.ndarray | None = None
    normal: np.ndarray | None = None


def static_check(scene: BinScene, xy: tuple[float, float], cup: CupConfig) -> StaticCheck:
    """Probe, seal and wrench checks at world ``xy``, without touching the scene."""
    return static_checks(scene, np.asarray([xy], np.float64), cup)[0]


def static_checks(scene: BinScene, xys: np.ndarray, cup: CupConfig) -> list[StaticCheck]:
    """``static_check`` at each of ``xys`` (N, 2): the rays of all of them in one go."""
    import pybullet as p

    params = cup.seal
    rings = probe_many(scene, xys, cup.radius_m, params.ring_samples, params.surface)
    bodies: dict[int, tuple[float, np.ndarray]] = {}  # mass and centre of mass, per object touched
    out = []
    for ring in rings:
        sealed = seal.evaluate_seal(ring, params)
        values = dict(sealed.values)
        name = None if sealed.target is None else scene.by_index(sealed.target).kind.name
        if not sealed.sealed:
            out.append(StaticCheck(sealed.outcome, sealed.target, name, values))
            continue
        assert sealed.point is not None and sealed.normal is not None and sealed.target is not None
        if sealed.target not in bodies:
            body, c = scene.by_index(sealed.target).body, scene.client
            bodies[sealed.target] = (float(p.getDynamicsInfo(body, -1, physicsClientId=c)[0]),
                                     np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=c)[0]))  # fmt: skip
        mass, com = bodies[sealed.target]
        contact, normal = np.asarray(sealed.point), np.asarray(sealed.normal)
        swung_com, swung_normal, swing_deg = seal.swing(com, contact, normal, params.max_swing_deg)
        force, moment = seal.static_load(mass, swung_com, contact, cup.lift_acceleration_m_s2)
        static = seal.check_wrench(
            force, moment, swung_normal, pull=cup.pull_n, radius_m=cup.radius_m, params=params
        )
        values.update(mass_kg=mass, lever_arm_m=float(np.hypot(*(com - contact)[:2])), swing_deg=swing_deg,
                      swung_lever_arm_m=float(np.hypot(*(swung_com - contact)[:2])))  # fmt: skip
        values.update(static.values)
        out.append(StaticCheck(static.outcome, sealed.target, name, values, contact, normal))
    return out


def attempt_pick(scene: BinScene, xy: tuple[float, float], cup: CupConfig) -> PickResult:
    """Lower the cup at world ``xy``, seal, lift, hold, read the sensor; a held object leaves the
    bin. The scene is settled afterwards when anything moved."""
    import pybullet as p

    params = cup.seal
    check = static_check(scene, xy, cup)
    values, name = dict(check.values), check.object_name
    if check.outcome != seal.HELD:
        return PickResult(check.outcome, check.object_index, name, values, 0.0)
    assert check.contact is not None and check.normal is not None and check.object_index is not None
    contact, normal = check.contact, check.normal
    body, c = scene.by_index(check.object_index).body, scene.client
    com, orn = (np.asarray(x) for x in p.getBasePositionAndOrientation(body, physicsClientId=c))

    # During the lift the bellows is a ball joint at the contact: the object swings freely, so
    # the lift checks the forces (pull, shear) that weight, inertia and snagging neighbours put
    # on the seal; moments were checked above, with the swing the bellows allows.
    # Attach where the lip sealed, keeping the object's pose: the constraint pivot is the contact.
    inv_pos, inv_orn = p.invertTransform(com.tolist(), orn.tolist())
    local_contact, _ = p.multiplyTransforms(inv_pos, inv_orn, contact.tolist(), [0, 0, 0, 1])
    rot = np.asarray(p.getMatrixFromQuaternion(orn.tolist())).reshape(3, 3)
    normal_local = rot.T @ normal
    joint = p.createConstraint(
        body, -1, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0], local_contact, contact.tolist(),
        physicsClientId=c,
    )  # fmt: skip
    dt = scene.config.time_step_s
    goal = scene.rim_z + cup.lift_clearance_m
    heights = _lift_profile(max(goal - contact[2], 0.01), cup.lift_speed_m_s, cup.lift_acceleration_m_s2, dt)
    heights = np.concatenate([heights, np.full(round(cup.hold_s / dt), heights[-1])])
    over, peak_ratio, broke = 0, 0.0, None
    for z in heights:
        p.changeConstraint(joint, jointChildPivot=[contact[0], contact[1], contact[2] + z], maxForce=5000,
                           physicsClientId=c)  # fmt: skip
        scene.step()
        reaction = np.asarray(p.getConstraintState(joint, physicsClientId=c))
        _, now_orn = p.getBasePositionAndOrientation(body, physicsClientId=c)
        n_world = np.asarray(p.getMatrixFromQuaternion(now_orn)).reshape(3, 3) @ normal_local
        live = seal.check_wrench(reaction[:3], np.zeros(3), n_world, pull=cup.pull_n,
                                 radius_m=cup.radius_m, params=params)  # fmt: skip
        peak_ratio = max(peak_ratio, live.values["normal_load_n"] / cup.pull_n)
        over = 0 if live.resisted else over + 1
        if over >= params.break_steps:
            broke = live
            break
    values["lift_peak_load_fraction"] = peak_ratio
    if broke is not None:
        p.removeConstraint(joint, physicsClientId=c)
        values.update({f"lift_{k}": v for k, v in broke.values.items()})
        values["lift_break_check"] = float(seal.WRENCH_CHECKS.index(broke.outcome))
        values["lift_height_m"] = float(z)
        scene.settle()
        return PickResult(seal.DROPPED, check.object_index, name, values, 0.0)
    p.removeConstraint(joint, physicsClientId=c)
    scene.remove(body)
    scene.settle()
    return PickResult(seal.HELD, check.object_index, name, values, cup.vacuum_kpa)
