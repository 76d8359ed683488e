"""Scene composition: gymnasium's ant/humanoid bodies placed in the gym_compete arenas with MjSpec.

The scenes follow the original gym_compete XMLs figure for figure (see ``docs/games.md`` of the
reference material): options RK4, dt 0.003, PGS with 1000 iterations; agents prefixed ``agent0/`` and
``agent1/``; a flat field with goal lines at x = +-4, the sumo ring, or the football pitch with ball
and goal. Two bodies differ from gymnasium's files as gym_compete's did: ant geoms collide
(``conaffinity=1``) and the humanoid's ``left_hip_y`` range is -120..20 degrees.

Masses and inertias are MuJoCo 1.31's: that version treated a capsule as a cylinder whose half-length
is extended by half the radius at each end. :func:`compile_scene` compiles such a shadow scene and
copies every body's mass, inertial frame and principal inertia into the real scene as an explicit
inertial, so geometry and contacts stay exact while the dynamics match what the zoo agents learnt on.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import mujoco
import numpy as np

ASSET_DIR = Path(gymnasium.__file__).resolve().parent / "envs" / "mujoco" / "assets"
AGENT_RGBA = ((0.5, 0.25, 0.25, 1.0), (0.25, 0.5, 0.5, 1.0))
ARENA_HALF_HEIGHT = 0.25
ARENA_XML_RADIUS = 4.5
GOAL_X = 4.0
ARENAS = ("field", "ring", "pitch")
_G = mujoco.mjtGeom


def _route_mujoco_warnings() -> None:
    """Send MuJoCo warnings to Python's ``warnings`` so no MUJOCO_LOG.TXT lands in the cwd."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(lambda msg: warnings.warn(f"MuJoCo: {msg}", RuntimeWarning, stacklevel=2))


_route_mujoco_warnings()


@dataclass(frozen=True)
class AgentPlacement:
    """One agent of a scene: body kind, torso position and yaw (degrees), optional heading marker."""

    kind: str
    pos: tuple[float, float, float]
    yaw: float = 0.0
    wind: bool = False

    def __post_init__(self):
        if self.kind not in ("ant", "humanoid"):
            raise ValueError(f"agent kind must be 'ant' or 'humanoid', got {self.kind!r}")


def _yaw_quat(yaw_deg: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.array([0.0, 0.0, np.deg2rad(yaw_deg)]), "xyz")
    return quat


def _rgb_texture(name: str) -> list[str]:
    roles = [""] * int(mujoco.mjtTextureRole.mjNTEXROLE)
    roles[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = name
    return roles


def _world_spec(arena: str) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = f"torchrl_ere_{arena}"
    spec.compiler.degree = True
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    opt = spec.option
    opt.timestep = 0.003
    opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    opt.solver = mujoco.mjtSolver.mjSOL_PGS
    opt.iterations = 1000
    spec.nuser_geom = 1
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1920, 1080  # render() up to full HD
    spec.default.joint.armature = 1.0
    spec.default.joint.damping = [1.0, 0.0, 0.0]
    spec.default.joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE

    checker = {"ring": ((0, 0.5, 0.5), (0, 0.6, 0.6)), "field": ((0.1, 0.1, 0.1), (0.3, 0.3, 0.3)),
               "pitch": ((0.1, 0.5, 0.1), (0.1, 0.4, 0.1))}[arena]
    spec.add_texture(type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[1, 1, 1], rgb2=[0, 0, 0], width=100, height=100)
    spec.add_texture(name="texgeom", type=mujoco.mjtTexture.mjTEXTURE_CUBE, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                     mark=mujoco.mjtMark.mjMARK_CROSS, markrgb=[1, 1, 1], random=0.01, rgb1=[0.8, 0.6, 0.4],
                     rgb2=[0.8, 0.6, 0.4], width=127, height=1278)
    spec.add_texture(name="texplane", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=checker[0], rgb2=checker[1], width=100, height=100)
    spec.add_material(name="MatPlane", textures=_rgb_texture("texplane"), texrepeat=[60, 60], specular=1,
                      shininess=1, reflectance=0.0 if arena == "pitch" else 0.5)
    spec.add_material(name="geom", textures=_rgb_texture("texgeom"), texuniform=True)

    world = spec.worldbody
    world.add_light(pos=[0, 0, 1.3], dir=[0, 0, -1.3], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[1, 1, 1], specular=[0.1, 0.1, 0.1],
                    cutoff=100, exponent=1)
    world.add_geom(name="floor", type=_G.mjGEOM_PLANE, size=[20, 20, 0.125], friction=[1, 0.1, 0.1], condim=3,
                   contype=1, conaffinity=1, material="MatPlane", rgba=[0.8, 0.9, 0.8, 1])
    line_alpha = 0.0 if arena == "ring" else 1.0
    for name, x in (("rightgoal", GOAL_X), ("leftgoal", -GOAL_X)):
        world.add_geom(name=name, type=_G.mjGEOM_CYLINDER, fromto=[x, -5, 0, x, 5, 0], size=[0.03, 0, 0],
                       rgba=[0.6, 0, 0, line_alpha])
    if arena == "ring":
        # conaffinity -1 is the original's 0xffffffff: every bit set.
        world.add_geom(name="arena", type=_G.mjGEOM_CYLINDER, pos=[0, 0, ARENA_HALF_HEIGHT],
                       size=[ARENA_XML_RADIUS, ARENA_HALF_HEIGHT, 0], contype=1, conaffinity=-1, condim=3,
                       friction=[1, 0.1, 0.1], rgba=[0.3, 0.3, 0.5, 0.8])
    elif arena == "pitch":
        world.add_geom(name="goalpost", type=_G.mjGEOM_BOX, pos=[GOAL_X + 0.05, 0, 0], size=[0.1, 3, 3],
                       contype=0, conaffinity=0, rgba=[0.6, 0, 0, 0.15])
        ball = world.add_body(name="ball", pos=[0, 0, 0.2])
        ball.add_joint(name="ball", type=mujoco.mjtJoint.mjJNT_FREE, armature=0, damping=[0.001, 0, 0],
                       limited=mujoco.mjtLimited.mjLIMITED_FALSE, stiffness=[0, 0, 0])
        ball.add_geom(name="ball", type=_G.mjGEOM_SPHERE, size=[0.15, 0, 0], mass=0.1)
    return spec


def _agent_spec(placement: AgentPlacement, index: int, parent: mujoco.MjSpec) -> mujoco.MjSpec:
    """A fresh gymnasium body spec with the gym_compete differences, ready to attach."""
    child = mujoco.MjSpec.from_file(str(ASSET_DIR / f"{placement.kind}.xml"))
    child.option.timestep = parent.option.timestep
    child.option.integrator = parent.option.integrator
    child.option.solver = parent.option.solver
    child.option.iterations = parent.option.iterations
    child.nkey = parent.nkey
    child.nuser_geom = parent.nuser_geom
    for geom in child.geoms:
        geom.material = ""  # set to the scene's own "geom" material once attached
        geom.rgba = AGENT_RGBA[index]
        if placement.kind == "ant":
            geom.conaffinity = 1
    for element in list(child.materials) + list(child.textures):
        child.delete(element)
    for body in child.bodies:
        if not body.name and body.joints:  # the ant's unnamed shin bodies, named after their joint
            body.name = body.joints[0].name
    if placement.kind == "humanoid":
        child.joint("left_hip_y").range = [-120, 20]
    torso = child.body("torso")
    torso.pos = [0, 0, 0]
    if placement.wind:
        torso.add_geom(name="wind", type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0.001, 0, 0], size=[0.05, 0, 0],
                       contype=0, conaffinity=0, condim=3, margin=0, mass=0, rgba=[0.3, 0.3, 0.8, 0.9])
    return child


def build_scene(arena: str, agents: tuple[AgentPlacement, AgentPlacement]) -> mujoco.MjSpec:
    """Compose a two-agent scene spec (``arena`` one of "field", "ring", "pitch")."""
    if arena not in ARENAS:
        raise ValueError(f"arena must be one of {ARENAS}, got {arena!r}")
    spec = _world_spec(arena)
    for i, placement in enumerate(agents):
        child = _agent_spec(placement, i, spec)
        frame = spec.worldbody.add_frame(pos=list(placement.pos), quat=_yaw_quat(placement.yaw))
        frame.attach_body(child.body("torso"), agent_prefix(i), "")
        if placement.kind == "humanoid":  # gym_compete's humanoids wear the textured "geom" material
            for geom in spec.geoms:
                if geom.name.startswith(agent_prefix(i)):
                    geom.material = "geom"
    return spec


def _as_legacy_cylinders(spec: mujoco.MjSpec) -> None:
    """Turn every capsule into MuJoCo 1.31's stand-in: a cylinder longer by r/2 at each end."""
    for geom in spec.geoms:
        if geom.type != _G.mjGEOM_CAPSULE:
            continue
        radius = geom.size[0]
        geom.type = _G.mjGEOM_CYLINDER
        if np.isnan(geom.fromto[0]):
            geom.size = [radius, geom.size[1] + radius / 2, 0]
        else:
            start, end = np.array(geom.fromto[:3]), np.array(geom.fromto[3:])
            axis = (end - start) / np.linalg.norm(end - start)
            geom.fromto = np.concatenate([start - axis * radius / 2, end + axis * radius / 2])


def compile_scene(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile ``spec`` with MuJoCo 1.31 body masses and inertias (written into ``spec`` as explicit
    inertials, so the spec is modified in place)."""
    shadow = spec.copy()
    _as_legacy_cylinders(shadow)
    legacy = shadow.compile()
    for body in spec.bodies:
        if body.name == "world":
            continue
        i = legacy.body(body.name).id
        body.explicitinertial = True
        body.mass = float(legacy.body_mass[i])
        body.ipos = legacy.body_ipos[i].copy()
        body.iquat = legacy.body_iquat[i].copy()
        body.inertia = legacy.body_inertia[i].copy()
        body.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO  # attached: child's
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
    model = spec.compile()
    if not np.allclose(model.body_mass, legacy.body_mass, rtol=1e-12, atol=0):
        raise RuntimeError("explicit inertials did not reproduce the MuJoCo 1.31 body masses")
    return model


def agent_prefix(index: int) -> str:
    return f"agent{index}/"
