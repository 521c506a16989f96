"""The collector: the robot-cell interface, the simulated bin, a replay of recordings, the loop.

``collect(CollectConfig(...))`` writes episodes from the pybullet bin; ``collect_cell`` runs the
same loop on any cell that implements ``robot.Cell`` (a lab's robot, ``docs/real-robot.md``);
``replay`` plays recorded episodes back through it. ``seal`` holds the suction seal and wrench
model; ``policies`` the policy interface and the random policy. Nothing here imports torch.
"""

from typing import TYPE_CHECKING

from suction_data.lazy import lazy_exports

if TYPE_CHECKING:
    from sim_collect.camera import CAMERA_PRESETS, CameraPreset, camera_preset
    from sim_collect.catalog import Catalog, ObjectKind, Primitive, load_catalog
    from sim_collect.collector import (
        CollectConfig,
        CollectResult,
        LoopConfig,
        Progress,
        SimCell,
        collect,
        collect_cell,
    )
    from sim_collect.cup import CupConfig, PickResult, attempt_pick
    from sim_collect.errors import CatalogError, SimulationError
    from sim_collect.noise import DepthNoise
    from sim_collect.playback import ReplayCell, ReplayPolicy, replay
    from sim_collect.policies import POLICIES, Policy, RandomPolicy, make_policy
    from sim_collect.robot import (
        Arm,
        Camera,
        Cell,
        EpisodeInfo,
        GroundTruth,
        PickReport,
        PickTarget,
        RobotError,
        VacuumSensor,
    )
    from sim_collect.scene import BinScene, SceneConfig, connect
    from sim_collect.seal import SealParams, evaluate_seal

_EXPORTS = {
    "CAMERA_PRESETS": "camera",
    "CameraPreset": "camera",
    "camera_preset": "camera",
    "Catalog": "catalog",
    "ObjectKind": "catalog",
    "Primitive": "catalog",
    "load_catalog": "catalog",
    "CollectConfig": "collector",
    "CollectResult": "collector",
    "LoopConfig": "collector",
    "Progress": "collector",
    "SimCell": "collector",
    "collect": "collector",
    "collect_cell": "collector",
    "CupConfig": "cup",
    "PickResult": "cup",
    "attempt_pick": "cup",
    "CatalogError": "errors",
    "SimulationError": "errors",
    "DepthNoise": "noise",
    "POLICIES": "policies",
    "Policy": "policies",
    "RandomPolicy": "policies",
    "make_policy": "policies",
    "ReplayCell": "playback",
    "ReplayPolicy": "playback",
    "replay": "playback",
    "Arm": "robot",
    "Camera": "robot",
    "Cell": "robot",
    "EpisodeInfo": "robot",
    "GroundTruth": "robot",
    "PickReport": "robot",
    "PickTarget": "robot",
    "RobotError": "robot",
    "VacuumSensor": "robot",
    "BinScene": "scene",
    "SceneConfig": "scene",
    "connect": "scene",
    "SealParams": "seal",
    "evaluate_seal": "seal",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

__all__ = [
    "CAMERA_PRESETS",
    "POLICIES",
    "Arm",
    "BinScene",
    "Camera",
    "CameraPreset",
    "Catalog",
    "CatalogError",
    "Cell",
    "CollectConfig",
    "CollectResult",
    "CupConfig",
    "DepthNoise",
    "EpisodeInfo",
    "GroundTruth",
    "LoopConfig",
    "ObjectKind",
    "PickReport",
    "PickResult",
    "PickTarget",
    "Policy",
    "Primitive",
    "Progress",
    "RandomPolicy",
    "ReplayCell",
    "ReplayPolicy",
    "RobotError",
    "SceneConfig",
    "SealParams",
    "SimCell",
    "SimulationError",
    "VacuumSensor",
    "attempt_pick",
    "camera_preset",
    "collect",
    "collect_cell",
    "connect",
    "evaluate_seal",
    "load_catalog",
    "make_policy",
    "replay",
]
