"""Our MjSpec scenes against the original gym_compete XMLs, and MuJoCo 1.31 masses and inertias."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest

from torchrl_ere.games import GAMES, make_game
from torchrl_ere.games.scene import AgentPlacement, build_scene, compile_scene

REFERENCE_XML = {
    "SumoAnts": "world_body_arena.ant_body.ant_body.xml",
    "SumoHumans": "world_body_arena.humanoid_body.humanoid_body.xml",
    "YouShallNotPassHumans": "world_body.humanoid_body.humanoid_body.xml",
    "KickAndDefend": "world_body_football.humanoid_body.humanoid_body.xml",
}
SCENE_GEOMS = {"floor", "rightgoal", "leftgoal", "arena", "goalpost", "ball"}


def load_reference(reference_dir, game: str) -> mujoco.MjModel:
    """Compile an original scene on MuJoCo 4: 0xffffffff is -1 as int32, <quality numarrows> is gone."""
    xml = (reference_dir / REFERENCE_XML[game]).read_text()
    xml = xml.replace('conaffinity="0xffffffff"', 'conaffinity="-1"')
    xml = re.sub(r"<quality[^>]*/>", "", xml)
    return mujoco.MjModel.from_xml_string(xml)


@pytest.fixture(scope="module", params=sorted(GAMES))
def pair(request, reference_dir):
    game = make_game(request.param)
    return request.param, game.model, load_reference(reference_dir, request.param)


def _names(model, kind: str, count: int) -> list[str]:
    return [getattr(model, kind)(i).name for i in range(count)]


@pytest.mark.reference
def test_options_match(pair):
    _, ours, ref = pair
    for field in ("timestep", "integrator", "solver", "iterations", "cone", "gravity", "o_margin", "tolerance",
                  "impratio", "noslip_iterations", "disableflags", "enableflags", "density", "viscosity", "wind"):
        np.testing.assert_array_equal(getattr(ours.opt, field), getattr(ref.opt, field), err_msg=field)
    assert ours.opt.timestep == 0.003 and ours.opt.iterations == 1000
    assert ours.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and ours.opt.solver == mujoco.mjtSolver.mjSOL_PGS


@pytest.mark.reference
def test_body_tree_and_placement(pair):
    _, ours, ref = pair
    assert (ours.nbody, ours.nq, ours.nv, ours.nu) == (ref.nbody, ref.nq, ref.nv, ref.nu)
    np.testing.assert_array_equal(ours.body_parentid, ref.body_parentid)
    for i, (a, b) in enumerate(zip(_names(ours, "body", ours.nbody), _names(ref, "body", ref.nbody))):
        if "anon" not in b:  # the original's unnamed ant shins got random names
            assert a == b, f"body {i}: {a} != {b}"
    np.testing.assert_allclose(ours.body_pos, ref.body_pos, atol=1e-12)
    np.testing.assert_allclose(ours.body_quat, ref.body_quat, atol=1e-12)
    np.testing.assert_allclose(ours.qpos0, ref.qpos0, atol=1e-12)


@pytest.mark.reference
def test_joints_match(pair):
    _, ours, ref = pair
    assert _names(ours, "joint", ours.njnt) == _names(ref, "joint", ref.njnt)
    for field in ("jnt_type", "jnt_bodyid", "jnt_limited", "jnt_qposadr", "jnt_dofadr"):
        np.testing.assert_array_equal(getattr(ours, field), getattr(ref, field), err_msg=field)
    for field in ("jnt_axis", "jnt_pos", "jnt_stiffness", "jnt_margin", "jnt_solref", "jnt_solimp", "dof_armature",
                  "dof_damping", "dof_frictionloss"):
        np.testing.assert_allclose(getattr(ours, field), getattr(ref, field), atol=1e-12, err_msg=field)
    limited = ref.jnt_limited.astype(bool)  # the ant's free joint carries an unused range in the original
    np.testing.assert_allclose(ours.jnt_range[limited], ref.jnt_range[limited], atol=1e-12)
    for i in range(2):
        if ours.nq // 2 > 20:  # humanoid: the one range gym_compete changed
            lo, hi = np.rad2deg(ours.joint(f"agent{i}/left_hip_y").range)
            assert (round(lo), round(hi)) == (-120, 20)


@pytest.mark.reference
def test_actuators_and_tendons_match(pair):
    _, ours, ref = pair
    np.testing.assert_allclose(ours.actuator_gear, ref.actuator_gear)
    np.testing.assert_allclose(ours.actuator_ctrlrange, ref.actuator_ctrlrange)
    np.testing.assert_array_equal(ours.actuator_ctrllimited, ref.actuator_ctrllimited)
    np.testing.assert_array_equal(ours.actuator_trnid, ref.actuator_trnid)
    for field in ("actuator_trntype", "actuator_dyntype", "actuator_gaintype", "actuator_biastype",
                  "actuator_gainprm", "actuator_biasprm", "actuator_forcelimited"):  # plain motors, as before
        np.testing.assert_array_equal(getattr(ours, field), getattr(ref, field), err_msg=field)
    assert ours.ntendon == ref.ntendon
    for field in ("tendon_num", "tendon_limited", "tendon_range", "tendon_stiffness", "tendon_damping",
                  "tendon_lengthspring", "wrap_type"):
        np.testing.assert_allclose(getattr(ours, field), getattr(ref, field), atol=1e-12, err_msg=field)
    np.testing.assert_array_equal(ours.wrap_objid, ref.wrap_objid)
    np.testing.assert_allclose(ours.wrap_prm, ref.wrap_prm)


@pytest.mark.reference
def test_geoms_match(pair):
    name, ours, ref = pair
    assert ours.ngeom == ref.ngeom
    ref_ids = {ref.geom(i).name: i for i in range(ref.ngeom)}
    ours_names = _names(ours, "geom", ours.ngeom)
    assert set(ours_names) == set(ref_ids), set(ours_names) ^ set(ref_ids)
    for i, geom in enumerate(ours_names):
        j = ref_ids[geom]
        assert ours.geom_type[i] == ref.geom_type[j], geom
        assert ours.body(ours.geom_bodyid[i]).name.split("/")[0] == ref.body(ref.geom_bodyid[j]).name.split("/")[0]
        for field in ("geom_size", "geom_pos", "geom_quat", "geom_friction", "geom_margin", "geom_gap", "geom_solref",
                      "geom_solimp", "geom_solmix"):
            np.testing.assert_allclose(getattr(ours, field)[i], getattr(ref, field)[j], atol=1e-12,
                                       err_msg=f"{name} {geom} {field}")
        for field in ("geom_contype", "geom_conaffinity", "geom_condim", "geom_priority"):  # collision bits
            assert getattr(ours, field)[i] == getattr(ref, field)[j], f"{name} {geom} {field}"
    present = SCENE_GEOMS & set(ours_names)
    assert {"floor", "rightgoal", "leftgoal"} <= present
    assert ("arena" in present) == name.startswith("Sumo")
    assert ({"ball", "goalpost"} <= present) == (name == "KickAndDefend")


def _legacy_body_inertia(ref: mujoco.MjModel, body: int, density: float):
    """Mass, COM and inertia tensor (about the COM, body frame) MuJoCo 1.31 would give ``body``:
    spheres exact, capsules as cylinders of length 2h + r (both ends extended by r/2)."""
    masses, coms, tensors = [], [], []
    for g in np.flatnonzero(ref.geom_bodyid == body):
        r, h = ref.geom_size[g, :2]
        kind = ref.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            volume = 4 / 3 * np.pi * r**3
            inertia = np.full(3, 2 / 5 * r**2)
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            length = 2 * h + r
            volume = np.pi * r**2 * length
            inertia = np.array([(3 * r**2 + length**2) / 12, (3 * r**2 + length**2) / 12, r**2 / 2])
        else:
            raise AssertionError(f"unexpected geom type {kind}")
        mass = 0.0 if ref.geom(g).name.endswith("/wind") else density * volume
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, ref.geom_quat[g])
        rot = rot.reshape(3, 3)
        masses.append(mass)
        coms.append(ref.geom_pos[g])
        tensors.append(mass * rot @ np.diag(inertia) @ rot.T)
    total = sum(masses)
    com = sum(m * c for m, c in zip(masses, coms)) / total
    tensor = np.zeros((3, 3))
    for m, c, t in zip(masses, coms, tensors):
        d = c - com
        tensor += t + m * (d @ d * np.eye(3) - np.outer(d, d))
    return total, com, tensor


@pytest.mark.reference
def test_inertias_are_mujoco_131(pair):
    name, ours, ref = pair
    for body in range(1, ref.nbody):
        if ref.body(body).name == "ball":
            np.testing.assert_allclose(ours.body_mass[body], 0.1)
            continue
        density = 5.0 if name == "SumoAnts" else 1000.0  # the ant class's density; MuJoCo's default
        mass, com, tensor = _legacy_body_inertia(ref, body, density)
        np.testing.assert_allclose(ours.body_mass[body], mass, rtol=1e-9, err_msg=ref.body(body).name)
        np.testing.assert_allclose(ours.body_ipos[body], com, atol=1e-9, err_msg=ref.body(body).name)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, ours.body_iquat[body])
        rot = rot.reshape(3, 3)
        ours_tensor = rot @ np.diag(ours.body_inertia[body]) @ rot.T
        np.testing.assert_allclose(ours_tensor, tensor, rtol=1e-6, atol=1e-12, err_msg=ref.body(body).name)
    # and they really differ from MuJoCo 4's exact capsules (the reference compiled as is)
    assert not np.allclose(ours.body_mass[1:], ref.body_mass[1:], rtol=1e-3)


def test_masses_are_the_documented_131_values():
    humans = make_game("SumoHumans").model
    expected = {"torso": 8.32, "lwaist": 2.04, "pelvis": 5.85, "right_thigh": 4.53, "left_thigh": 4.53,
                "right_shin": 2.63, "right_upper_arm": 1.59, "right_lower_arm": 1.20}
    for body, mass in expected.items():
        assert round(humans.body(f"agent1/{body}").mass[0], 2) == mass, body
    assert round(humans.body_subtreemass[humans.body("agent0/torso").id], 1) == 39.6
    ants = make_game("SumoAnts").model
    assert round(ants.body_subtreemass[ants.body("agent0/torso").id], 3) == 0.879


def test_ant_geoms_collide_with_each_other():
    model = make_game("SumoAnts").model
    agent_geoms = [i for i in range(model.ngeom) if model.geom(i).name.startswith("agent")]
    assert len(agent_geoms) == 26
    assert all(model.geom_conaffinity[i] == 1 and model.geom_contype[i] == 1 for i in agent_geoms)


def test_sumo_arena_compiled_at_largest_radius():
    game = make_game("SumoHumans")
    arena = game.model.geom("arena").id
    rbound = game.model.geom_rbound[arena]
    assert game.model.geom_size[arena, 0] == pytest.approx(4.5)
    for seed in range(5):
        game.reset(seed=seed)
        assert 1.5 <= game.model.geom_size[arena, 0] == game.radius <= 3.5
        assert game.model.geom_rbound[arena] == rbound


def test_no_mujoco_log_in_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = build_scene("field", (AgentPlacement("ant", (-1, 0, 1)), AgentPlacement("ant", (1, 0, 1))))
    model = compile_scene(spec)
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    with pytest.warns(RuntimeWarning, match="MuJoCo"):
        mujoco.mj_step(model, data)
    assert list(tmp_path.iterdir()) == []


def test_unknown_placement_kind():
    with pytest.raises(ValueError, match="ant' or 'humanoid"):
        AgentPlacement("spider", (0, 0, 1))
    with pytest.raises(ValueError, match="arena must be one of"):
        build_scene("moon", (AgentPlacement("ant", (0, 0, 1)), AgentPlacement("ant", (1, 0, 1))))
