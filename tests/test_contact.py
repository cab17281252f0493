"""One contact model: ``[contact]`` parsed and checked, carried by Motions, and the same floor in
MuJoCo as in the plan (sliding friction measured in MuJoCo against mu; the yaw friction MuJoCo
gives is at least the plan's limit, so a plan that keeps to it is not asking for more)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ocp_dance.contact import ContactMismatch, ContactModel, equivalent_friction_radius
from ocp_dance.errors import InputError, ProblemDefinitionError
from ocp_dance.motion import Motion
from ocp_dance.problem import load_problem
from ocp_dance.robots import load_robot
from ocp_dance.robots.registry import CONFIG_DIR, RobotConfigError, load_motion_robot, robot_from_spec, robot_spec

SOLE = (0.2043, 0.1241)


def test_defaults_and_derived_quantities():
    c = ContactModel(sole_size=SOLE)
    assert c.mu == 0.5 and c.yaw_model == "uniform_pressure" and c.cone == "pyramidal" and c.mujoco_grid == (5, 3)
    assert c.r_yaw == pytest.approx(equivalent_friction_radius(SOLE))
    pts = c.sole_points()
    assert pts.shape == (15, 2) and np.abs(pts).max(axis=0) == pytest.approx(np.array(SOLE) / 2)
    np.testing.assert_allclose(c.yaw_limit([100.0, -3.0]), [0.5 * 100 * c.r_yaw, 0.0])
    r = ContactModel.from_table({"yaw_model": "radius", "yaw_radius_m": 0.03}, "f.toml", base=c)
    assert r.r_yaw == 0.03 and r.mu == 0.5
    assert c.with_mu(0.4).mu == 0.4 and c.with_mu(0.4).sole_size == c.sole_size
    assert ContactModel.from_dict(c.as_dict()) == c


@pytest.mark.parametrize("table, field", [
    ({"mu": 0.0}, "contact.mu"), ({"mu": "x"}, "contact.mu"), ({"mu": True}, "contact.mu"),
    ({"friction": 1.0}, "contact.friction"), ({"cone": "round"}, "contact.cone"), ({"mujoco_grid": [1, 3]}, "contact.mujoco_grid"),
    ({"yaw_model": "radius"}, "contact.yaw_radius_m"), ({"solref": [0.02]}, "contact.solref"),
    ({"solimp": [0.99, 0.9, 0.001, 0.5, 2]}, "contact.solimp"), ({"sole_size": [0.2, -0.1]}, "contact.sole_size"),
])
def test_bad_tables_name_the_field(table, field):
    with pytest.raises(InputError) as e:
        ContactModel.from_table(table, "robot.toml", base=ContactModel(sole_size=SOLE))
    assert e.value.field == field and "\n" not in str(e.value)


def _robot_copy(tmp_path: Path, extra: str) -> Path:
    p = tmp_path / "mytalos.toml"
    p.write_text((CONFIG_DIR / "talos.toml").read_text() + "\n" + extra)
    return p


def test_robot_toml_contact_table(tmp_path):
    talos = load_robot("talos")
    assert talos.contact.sole_size == tuple(talos.sole_size) and talos.contact.mu == 0.5
    r = load_robot(_robot_copy(tmp_path, "[contact]\nmu = 0.7\ncone = \"elliptic\"\n"))
    assert r.contact.mu == 0.7 and r.contact.cone == "elliptic" and r.contact.sole_size == talos.contact.sole_size
    with pytest.raises(RobotConfigError) as e:
        load_robot(_robot_copy(tmp_path, "[contact]\nmu = -1\n"), cache=False)
    assert "contact.mu" in str(e.value)


def test_problem_contact_table_is_checked_at_load(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('capture = "synthetic"\n[contact]\nmu = 0.4\n')
    assert load_problem(p).tables["contact"] == {"mu": 0.4}
    p.write_text('capture = "synthetic"\n[contact]\nmu = 4\n')
    with pytest.raises(ProblemDefinitionError, match="contact.mu"):
        load_problem(p)
    p.write_text('capture = "synthetic"\n[baseline]\nmu = 0.4\n')
    with pytest.raises(ProblemDefinitionError, match=r"baseline.mu.*\[contact\] mu"):
        from ocp_dance.baseline.generate import options_from_table

        options_from_table(load_problem(p).tables["baseline"], p)


def _standing_motion(robot, n=5):
    q0 = robot.standing_q()
    return Motion(t=np.arange(n) * 0.005, q=np.tile(q0, (n, 1)), joint_names=list(robot.actuated_joints),
                  robot=robot.name, contact=np.ones((n, 2), bool), zmp_ref=np.zeros((n, 2)), urdf=robot.urdf,
                  sole_frames=list(robot.sole_frames), sole_offsets=np.asarray(robot.sole_offsets),
                  sole_size=np.asarray(robot.sole_size), method="test", stats={}, robot_spec=robot_spec(robot))


def test_motion_carries_its_robot_and_floor(tmp_path):
    """A Motion of a robot TOML that is gone, with a problem's contact override, finds both again."""
    path = _robot_copy(tmp_path, "")
    robot = load_robot(path)
    robot = dataclasses.replace(robot, contact=robot.contact.with_mu(0.42))
    m = _standing_motion(robot)
    m.save(tmp_path / "motion.npz")
    path.unlink()
    back = Motion.load(tmp_path / "motion.npz")
    r2 = load_motion_robot(back)
    assert r2.name == robot.name and r2.contact.mu == 0.42 and r2.nq == robot.nq
    assert back.plan_contact == robot.contact
    assert load_motion_robot(_standing_motion(load_robot("talos"))) is load_robot("talos")
    with pytest.raises(RobotConfigError, match="robot_json.toml"):
        robot_from_spec({k: v for k, v in robot_spec(robot).items() if k != "toml"})


def test_mismatched_floor_is_an_error():
    pytest.importorskip("mujoco")
    from ocp_dance.evaluate import evaluate
    from ocp_dance.sim.run import simulate

    talos = load_robot("talos")
    m = _standing_motion(talos)
    slippery = dataclasses.replace(talos, contact=talos.contact.with_mu(0.3))
    with pytest.raises(ContactMismatch, match="contact.mu"):
        simulate(m, slippery)
    with pytest.raises(ContactMismatch, match="contact.mu"):
        evaluate(m, robot=slippery, collision_stride=0)


def _sole_on_floor(contact: ContactModel, mass: float):
    """A rigid block of the sole's size, weight ``mass`` g on the sole, on the MuJoCo floor of
    ``build_model``'s contact settings: (model, data) at rest."""
    import mujoco

    from ocp_dance.sim.model import floor_and_sole_geoms

    spec = mujoco.MjSpec()
    spec.option.timestep = 0.001
    body = spec.worldbody.add_body(pos=[0, 0, 0.0]); body.add_freejoint()
    floor_and_sole_geoms(spec, spec.worldbody, [(body, np.zeros(3), np.eye(3))], contact)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], pos=[0, 0, 0.05], mass=mass,
                  contype=0, conaffinity=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(300):
        mujoco.mj_step(model, data)
    return model, data


def _onset(model, data, axis: int, limit: float) -> float:
    """The applied force (axis 0) or yaw moment (axis 5) at which the block starts to move,
    ramped from 0 to ``limit`` over 6 s, as a fraction of ``limit``."""
    import mujoco

    for s in range(6000):
        data.xfrc_applied[1, axis] = limit * s / 6000
        mujoco.mj_step(model, data)
        if abs(data.qvel[axis if axis < 3 else 5]) > 0.02:
            return s / 6000
    return np.inf


def test_mujoco_floor_is_the_plans():
    pytest.importorskip("mujoco")
    c = ContactModel(sole_size=SOLE, mu=0.5)
    mass, g = 80.0, 9.81
    model, data = _sole_on_floor(c, mass)
    slide = _onset(model, data, 0, 1.5 * c.mu * mass * g) * 1.5
    assert slide == pytest.approx(1.0, abs=0.08)  # sliding starts at mu f_z (the ramp lags a little)
    model, data = _sole_on_floor(c, mass)
    spin = _onset(model, data, 5, 3.0 * float(c.yaw_limit(mass * g))) * 3.0
    # MuJoCo's sole is a set of point contacts: their yaw friction is at least the plan's
    # uniform-pressure limit (the plan is not asking for more than the floor gives)
    assert 1.0 <= spin <= 1.35
