"""The simulated bin: pybullet scene, suction cup and vacuum sensor, and the collector loop.

``collect(CollectConfig(...))`` writes episodes; ``seal`` holds the suction seal and wrench
model; ``policies`` the policy interface and the random policy. Nothing here imports torch.
"""

from sim_collect.camera import CAMERA_PRESETS, CameraPreset, camera_preset
from sim_collect.catalog import Catalog, ObjectKind, Primitive, load_catalog
from sim_collect.collector import CollectConfig, CollectResult, Progress, collect
from sim_collect.cup import CupConfig, PickResult, attempt_pick
from sim_collect.errors import CatalogError, SimulationError
from sim_collect.noise import DepthNoise
from sim_collect.policies import POLICIES, Policy, RandomPolicy, make_policy
from sim_collect.scene import BinScene, SceneConfig, connect
from sim_collect.seal import SealParams, evaluate_seal

__all__ = [
    "CAMERA_PRESETS",
    "POLICIES",
    "BinScene",
    "CameraPreset",
    "Catalog",
    "CatalogError",
    "CollectConfig",
    "CollectResult",
    "CupConfig",
    "DepthNoise",
    "ObjectKind",
    "PickResult",
    "Policy",
    "Primitive",
    "Progress",
    "RandomPolicy",
    "SceneConfig",
    "SealParams",
    "SimulationError",
    "attempt_pick",
    "camera_preset",
    "collect",
    "connect",
    "evaluate_seal",
    "load_catalog",
    "make_policy",
]
