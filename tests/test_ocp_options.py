"""The problem file's [ocp] table: defaults, and one clear line per bad field."""

from __future__ import annotations

import pytest

from ocp_dance.errors import ProblemDefinitionError
from ocp_dance.ocp.options import ocp_options
from ocp_dance.ocp.problem import Margins


def test_defaults_and_overrides():
    o = ocp_options(None, "p.toml")
    assert o.dt_ocp == 0.04 and o.landing == "free" and o.codegen is True and o.warm_start == "nominal"
    o = ocp_options({"dt_ocp": 0.05, "landing": "fixed", "codegen": False, "weights": {"landing": 10.0},
                     "margins": {"cop": 0.02}, "warm_start": "baseline"}, "p.toml")
    assert o.dt_ocp == 0.05 and o.landing == "fixed" and not o.codegen and o.warm_start == "baseline"
    assert o.weights.landing == 10.0 and o.margins.cop == 0.02 and o.margins.yaw_friction == Margins().yaw_friction


@pytest.mark.parametrize("table, field", [
    ({"dt": 0.04}, "ocp.dt"),
    ({"dt_ocp": 0.5}, "ocp.dt_ocp"),
    ({"dt_ocp": True}, "ocp.dt_ocp"),
    ({"landing": "loose"}, "ocp.landing"),
    ({"codegen": "yes"}, "ocp.codegen"),
    ({"warm_start": "previous"}, "ocp.warm_start"),
    ({"max_iter": 0}, "ocp.max_iter"),
    ({"execution_rounds": -1}, "ocp.execution_rounds"),
    ({"workers": -1}, "ocp.workers"),
    ({"workers": 1.5}, "ocp.workers"),
    ({"execution_check": 1}, "ocp.execution_check"),
    ({"margins": {"mu": 0.4}}, "ocp.margins.mu"),
    ({"weights": {"lnding": 1.0}}, "ocp.weights.lnding"),
    ({"margins": {"cop": -0.01}}, "ocp.margins.cop"),
    ({"margins": {"friction": 1.5}}, "ocp.margins.friction"),
    ({"margins": {"friction": 0}}, "ocp.margins.friction"),
    ({"window_s": 5.0, "overlap_s": 6.0}, "ocp.overlap_s"),
])
def test_bad_fields_name_the_field(table, field):
    with pytest.raises(ProblemDefinitionError) as e:
        ocp_options(table, "p.toml")
    msg = str(e.value)
    assert "p.toml" in msg and field in msg and "\n" not in msg


def test_threads_from_the_environment(monkeypatch):
    from ocp_dance.errors import InputError
    from ocp_dance.ocp.transcription import threads

    monkeypatch.setenv("OCP_DANCE_THREADS", "3")
    assert threads() == 3
    monkeypatch.setenv("OCP_DANCE_THREADS", "zero")
    with pytest.raises(InputError, match="OCP_DANCE_THREADS"):
        threads()
    monkeypatch.delenv("OCP_DANCE_THREADS")
    assert 1 <= threads() <= 8
