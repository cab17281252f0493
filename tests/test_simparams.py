"""[sim]: one checked table for MuJoCo's execution (servo gains, stabilizer, step, fall rule),
on the robot and overridable per problem; the MuJoCo model is built from it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ocp_dance.errors import InputError, ProblemDefinitionError
from ocp_dance.problem import load_problem
from ocp_dance.robots import load_robot
from ocp_dance.robots.registry import robot_from_spec, robot_spec
from ocp_dance.simparams import SimParams


@pytest.mark.parametrize("table, field", [
    ({"servo_kp": 1.0}, "sim.servo_kp"), ({"timestep_s": 0.0}, "sim.timestep_s"), ({"fall_height": 1.5}, "sim.fall_height"),
    ({"noslip_iterations": 2.5}, "sim.noslip_iterations"), ({"stabilizer_k_com": 3.0}, "sim.stabilizer_k_com"),
    ({"servo_kp_per_kg": True}, "sim.servo_kp_per_kg"),
])
def test_bad_values_name_the_key(table, field):
    with pytest.raises(InputError) as e:
        SimParams.from_table(table, "p.toml")
    assert e.value.field == field and "\n" not in str(e.value)


def test_gains_and_overrides():
    p = SimParams.from_table({"servo_kp_per_kg": 40.0}, "p.toml")
    kp, kd = p.servo_gains(10.0)
    assert kp == pytest.approx(400.0) and kd == pytest.approx(2 * np.sqrt(400.0 * p.servo_kd_inertia))
    assert p.servo_gains(0.1)[0] == pytest.approx(40.0 * 0.5)
    q = SimParams.from_table({"timestep_s": 0.002}, "p.toml", base=p)
    assert q.servo_kp_per_kg == 40.0 and q.timestep_s == 0.002


def test_problem_sim_table_checked_at_load(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('capture = "synthetic"\n[sim]\nstabilizer_k_zmp = 9.0\n')
    with pytest.raises(ProblemDefinitionError, match="sim.stabilizer_k_com"):
        load_problem(f)


def test_mujoco_model_follows_the_robots_sim_table():
    pytest.importorskip("mujoco")
    from ocp_dance.sim.model import build_model

    talos = load_robot("talos")
    soft = dataclasses.replace(talos, sim=SimParams.from_table({"servo_kp_per_kg": 0.5 * talos.sim.servo_kp_per_kg,
                                                                "timestep_s": 0.002}, "t"))
    a, b = build_model(talos), build_model(soft)
    np.testing.assert_allclose(b.kp, 0.5 * a.kp)
    np.testing.assert_allclose(b.model.actuator_gainprm[:, 0], b.kp)
    assert b.model.opt.timestep == 0.002
    # a Motion carries the robot's [sim] table
    assert robot_from_spec(robot_spec(soft)).sim == soft.sim
