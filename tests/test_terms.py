"""The transcription as layout / terms / assembly: one Group object adds a constraint group.

A new group, a ceiling on the centre of mass written here and nowhere else (its residual on
the knot context, the knots where it applies and its bounds), is transcribed like the
product's groups: its rows are in g under its name with the centre of mass of numeric
Pinocchio, the structured Jacobian and Hessian still equal CasADi's own differentiation of
the whole NLP, the solver's re-check reports it by name, and the solved motion meets it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from test_ocp_step import NO_PROXIES, knot_state, one_step  # noqa: E402

from ocp_dance.ocp.layout import knot_layout
from ocp_dance.ocp.problem import make_problem
from ocp_dance.ocp.solve import solve
from ocp_dance.ocp.terms import BOUNDS, CONSTRAINTS, GROUPS, Group, Residual
from ocp_dance.ocp.transcription import transcribe

DROP = 0.01  # [m] the ceiling: 1 cm below the unconstrained plan's lowest centre of mass

COM_Z = Residual("com_z", "knot", lambda c: c.com[2])


def com_ceiling(top: float) -> Group:
    """Every knot's centre of mass at most ``top`` [m] high: the whole group, in one place."""
    def where(S, rows):
        for k in range(S.K):
            rows.pick(k, (0,), -np.inf, top)
    return Group("com_ceiling", "centre of mass at most a given height [m]", (COM_Z,), where)


@pytest.fixture(scope="module")
def problem(talos):
    return make_problem(talos, one_step(talos, 0.2), window=(0.4, 1.4), dt_ocp=0.04)


def test_groups_are_named_once():
    names = [g.name for g in CONSTRAINTS + BOUNDS]
    assert len(names) == len(set(names)) and list(GROUPS) == names
    assert all(GROUPS[n] for n in names)  # every group says what it means


def test_layout_names_the_blocks_of_a_knot():
    L = knot_layout(19)
    assert L.names == ("dq", "v", "a", "f", "s", "j") and L.size == 3 * 19 + 44
    assert L.sl("s") == slice(3 * 19 + 32, 3 * 19 + 38)
    assert list(L.index("s", (0, 2), [0, 3])) == [89, 91, 3 * 101 + 89, 3 * 101 + 91]
    with pytest.raises(KeyError, match="no block 'w'"):
        L.sl("w")


def test_a_group_added_in_one_place_is_transcribed_differentiated_and_rechecked(talos):
    problem = make_problem(talos, one_step(talos, 0.2), window=(0.5, 0.8), dt_ocp=0.04)  # small: expanded below
    base = transcribe(problem, coll_pairs=(), proxies=NO_PROXIES)
    nlp = transcribe(problem, coll_pairs=(), proxies=NO_PROXIES, groups=CONSTRAINTS + (com_ceiling(0.8),))
    sl = nlp.g_groups["com_ceiling"]
    K = problem.n_knots
    assert sl.stop - sl.start == K and sl.start == base.lbg.size  # appended after the product's rows
    assert np.all(nlp.ubg[sl] == 0.8) and np.all(nlp.lbg[sl] == -np.inf)
    # its rows are the centre of mass of numeric Pinocchio at each knot's state
    rng = np.random.default_rng(2)
    x = nlp.x0 + 0.02 * rng.standard_normal(nlp.x0.shape)
    g = np.asarray(ca.Function("g", [nlp.x], [nlp.g])(x)).ravel()
    model, data = nlp.twin.model, nlp.twin.model.createData()
    Z = x.reshape(K, -1)
    com = [pin.centerOfMass(model, data, knot_state(nlp, Z[k], k)[0])[2] for k in range(K)]
    assert np.abs(g[sl] - com).max() < 1e-12
    assert np.array_equal(g[:sl.start], np.asarray(ca.Function("g", [base.x], [base.g])(x)).ravel())
    # the structured derivatives still equal CasADi's own of the whole NLP, with its rows
    ref = ca.nlpsol("ref", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g},
                    {"expand": True, "print_time": False, "ipopt": {"print_level": 0}})
    lam = np.zeros(nlp.g.numel())
    lam[sl] = rng.standard_normal(K)  # only the new rows' curvature (the others are tested elsewhere)
    _, J_ref = ref.get_function("nlp_jac_g")(x, [])
    _, J = nlp.functions["jac_g"](x, [])
    assert np.abs(ca.DM(J).full()[sl] - ca.DM(J_ref).full()[sl]).max() < 1e-10
    H_ref = ca.DM(ref.get_function("nlp_hess_l")(x, [], 0.0, lam)).full()
    H = ca.DM(nlp.functions["hess_lag"](x, [], 0.0, lam)).full()
    assert np.abs(H_ref).max() > 1e-3 and np.abs(np.triu(H) - np.triu(H_ref)).max() < 1e-9


def test_a_binding_new_group_is_solved_and_reported(problem):
    free = solve(transcribe(problem, coll_pairs=(), proxies=NO_PROXIES))
    assert free.success, free.summary()
    model, data = free.nlp.twin.model, free.nlp.twin.model.createData()
    com_free = np.array([pin.centerOfMass(model, data, q)[2] for q in free.q_reduced])
    top = float(com_free.min()) - DROP
    nlp = transcribe(problem, coll_pairs=(), proxies=NO_PROXIES, groups=CONSTRAINTS + (com_ceiling(top),))
    r = solve(nlp, x0=free.x)
    assert r.success, r.summary()
    assert "com_ceiling" in r.violations and r.violations["com_ceiling"] < 1e-6
    com = np.array([pin.centerOfMass(model, data, q)[2] for q in r.q_reduced])
    assert com.max() <= top + 1e-6 and com.max() > top - 1e-4  # it binds
    # and it is reported by name when it cannot hold
    low = transcribe(problem, coll_pairs=(), proxies=NO_PROXIES, groups=CONSTRAINTS + (com_ceiling(0.2),))
    bad = solve(low, max_iter=15, max_wall_time=20.0)
    assert not bad.success and "com_ceiling" in bad.violated, bad.summary()
