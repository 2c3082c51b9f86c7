"""Compile a body's MJCF with the task config's numbers; draw its terrain.

The XML files beside this module hold the bodies' structure (docs/experiment.md §2). What the task
config sets is applied here through `mujoco.MjSpec` before compiling: segment lengths
and radii, start height, geom density (x mass_scale, which scales every mass and
inertia alike) and friction, and the terrain height field (x extent, sample spacing). For
`flat=True` the ground is a plane instead of a zero height field: MuJoCo would
otherwise make one contact per height-field prism under a flat foot, about five
times slower for the same physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from muscoord.config import ConfigError
from muscoord.task import validate_task

BODIES_DIR = Path(__file__).resolve().parent

ROOT_JOINTS = ("rootx", "rootz", "rooty")  # planar root: slide x, slide z, hinge pitch


@dataclass(frozen=True)
class BodyModel:
    """A compiled body and the indices the env needs.

    model: the MjModel; joints: actuated joint names in experiment §2's order; pairs: the
    joint indices each muscle pair spans, monoarticular pairs first (one per joint,
    same order) then biarticular ones; sensor slices into `sensordata` for the
    substep trace (`angle`, `velocity`, `torque` [n_joints each], `ground` [n_legs]
    on the biped); tip sites (biped shank tips) for the feet's fore-aft order.
    """

    model: mujoco.MjModel
    joints: tuple[str, ...]
    pairs: tuple[tuple[int, ...], ...]
    sensors: dict[str, slice]
    tip_sites: tuple[int, ...]
    terrain_samples: int  # heights per row of the height field (0 for flat ground)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)


def _apply_segments(spec, segments, init_z: float) -> None:
    """Set segment lengths and radii (m) and the start height on the spec.

    Each leg hangs from the torso's bottom: thigh bodies at -torso/2, shank bodies at
    -thigh, feet (and shank-tip sites) at -shank; capsules run down their segment.
    """
    torso, thigh, shank = segments.torso, segments.thigh, segments.shank
    root = spec.body("torso")
    root.pos = [0.0, 0.0, init_z]
    spec.joint("rootz").ref = init_z
    spec.geom("torso_geom").fromto = [0, 0, torso.length / 2, 0, 0, -torso.length / 2]
    spec.geom("torso_geom").size = [torso.radius, 0, 0]
    for body in spec.bodies:
        name = body.name
        if name.startswith("thigh"):
            body.pos = [0.0, 0.0, -torso.length / 2]
            _capsule(spec.geom(f"{name}_geom"), thigh.length, thigh.radius)
        elif name.startswith("shank"):
            body.pos = [0.0, 0.0, -thigh.length]
            _capsule(spec.geom(f"{name}_geom"), shank.length, shank.radius)
        elif name.startswith("foot"):
            foot = segments.foot
            body.pos = [0.0, 0.0, -shank.length]
            geom = spec.geom(f"{name}_geom")
            geom.fromto = [-foot.back, 0, 0, foot.front, 0, 0]
            geom.size = [foot.radius, 0, 0]
    for site in spec.sites:
        if site.name.startswith("tip"):
            site.pos = [0.0, 0.0, -shank.length]


def _capsule(geom, length: float, radius: float) -> None:
    geom.fromto = [0, 0, 0, 0, 0, -length]
    geom.size = [radius, 0, 0]


def compile_model(task, flat: bool = False) -> BodyModel:
    """Build the MjModel of `task` (a task config: conf/task/*.yaml), validated first.

    Raises ConfigError naming a bad value (non-positive density, unordered range, ...).
    """
    validate_task(task)
    path = BODIES_DIR / str(task.mjcf)
    if not path.is_file():
        raise ConfigError(f"task.mjcf {task.mjcf!r}: no such file in {BODIES_DIR}")
    spec = mujoco.MjSpec.from_file(str(path))
    spec.option.timestep = 1.0 / float(task.sim_hz)
    density = float(task.density) * float(task.mass_scale)
    for geom in spec.geoms:
        if geom.name == "ground":
            geom.friction[0] = float(task.friction.ground)
            continue
        geom.density = density
        part = "foot" if geom.name.startswith("foot") else "body"
        geom.friction[0] = float(task.friction[part])
    _apply_segments(spec, task.segments, float(task.init_z))

    ground = spec.geom("ground")
    hfield = spec.hfields[0]
    terrain = task.terrain
    spacing, length = float(terrain.spacing), float(terrain.length)
    max_height = float(terrain.max_height)
    if flat:
        ground.type = mujoco.mjtGeom.mjGEOM_PLANE
        ground.size = [length, 1.0, 0.1]
        ground.pos = [float(terrain.x_min) + length / 2, 0.0, 0.0]
        ground.hfieldname = ""
        spec.delete(hfield)
        samples = 0
    else:
        samples = int(round(length / spacing)) + 1
        hfield.nrow = 2  # the plane's y: both rows carry the same profile
        hfield.ncol = samples
        half = (samples - 1) * spacing / 2
        hfield.size = [half, 0.5, max_height, 0.1]
        hfield.userdata = [0.0] * (2 * samples)
        ground.pos = [float(terrain.x_min) + half, 0.0, 0.0]
    model = spec.compile()

    joints = tuple(str(j) for j in task.joints)
    index = {name: i for i, name in enumerate(joints)}
    for name in joints:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) < 0:
            raise ConfigError(f"task.joints: {name!r} is not a joint of {task.mjcf}")
    pairs = [(i,) for i in range(len(joints))]
    for pair in task.biarticular:
        unknown = [j for j in pair if j not in index]
        if unknown:
            raise ConfigError(f"task.biarticular: unknown joints {unknown}; joints: {list(joints)}")
        pairs.append(tuple(index[j] for j in pair))
    if model.nu != len(pairs):
        raise ConfigError(f"{task.mjcf} has {model.nu} actuators for {len(pairs)} muscle pairs")

    n = len(joints)
    sensors = {"angle": slice(0, n), "velocity": slice(n, 2 * n), "torque": slice(2 * n, 3 * n)}
    if model.nsensordata > 3 * n:
        sensors["ground"] = slice(3 * n, model.nsensordata)
    tip_sites = tuple(
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in ("tip_left", "tip_right")
    )
    tip_sites = tuple(s for s in tip_sites if s >= 0)
    return BodyModel(model, joints, tuple(pairs), sensors, tip_sites, samples)


def terrain_heights(rng: np.random.Generator, samples: int, max_height: float) -> np.ndarray:
    """Heights in m, [samples] from U(0, max_height): one profile along x."""
    return rng.uniform(0.0, max_height, size=samples)
