"""PIDPBC in rooms with one job: the controller (parameters, equilibrium, Lyapunov terms),
the gain conditions (pidpbc_pin.gains) and the engine's protocol (pidpbc_pin._engine_adapter).

The split keeps every public member of PIDPBC, the names exported before, and one direction
of import (the lower rooms never import the controller); the sampled-data tick, now written
once for every variant, is checked against the paper's update composed by hand.
"""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _engine_adapter, controller, gains

ROOT = Path(pp.__file__).resolve().parent

#: PIDPBC's public members before the split (the class of 1,227 lines)
PUBLIC = (
    "auxiliary_initial auxiliary_rate auxiliary_states check_class check_det check_gains "
    "control control_unchecked controller_rates coupling_potential_star derivative_drift "
    "desired_inertia desired_potential det_gain diagnostics discrete dissipation_rate "
    "evaluate form initial_filter_state initial_integrator initial_state input_u "
    "integrator_jump law_parameters linearize lyapunov model_field nonlinear_gain "
    "plain_evaluate plain_sampled_update poles potential_slope sampled_update "
    "sampled_update_unchecked signal_batch state_jump state_size static_torque stop_margin "
    "stop_name stop_reason stop_status storage to_iosystem torque tustin with_form "
    "with_setpoint y_d z1_equilibrium"
).split()

#: a tick composed of public pieces against the engine's tick: rounding only
TOL = 1e-12


@pytest.fixture(scope="module")
def incline():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def ctrl(incline):
    return pp.SEC_6_2.controller(incline)


def _imports(module: str) -> set[str]:
    """The package modules that ``pidpbc_pin.<module>`` imports (relative imports)."""
    tree = ast.parse((ROOT / f"{module}.py").read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            found |= {node.module} if node.module else {a.name for a in node.names}
    return found


def test_every_public_member_of_pidpbc_is_kept(ctrl):
    missing = [name for name in PUBLIC if not hasattr(ctrl, name)]
    assert not missing, missing


def test_the_lower_rooms_never_import_the_controller():
    for module in ("gains", "_engine_adapter", "_pidpbc_like", "discrete", "linearization"):
        assert "controller" not in _imports(module), module
    assert {"gains", "_engine_adapter"} <= _imports("controller")


def test_names_exported_before_stay_where_they_were():
    assert pp.GainReport is controller.GainReport is gains.GainReport
    for name in ("A5_MARGIN", "HESSIAN_RTOL", "VD_RTOL", "RHP_POLE_RTOL"):
        assert getattr(controller, name) == getattr(gains, name), name
    assert issubclass(pp.PIDPBC, _engine_adapter.EngineAdapter)


def test_the_shortcut_is_the_function(ctrl):
    domain = dict(pp.SEC_6_2.operating_range)
    a = ctrl.check_gains(samples=16, domain=domain, seed=3)
    b = gains.check_gains(ctrl, samples=16, domain=domain, seed=3)
    assert a.to_dict() == b.to_dict()
    assert [r.name for r in a] == ["A5", "A7", "Lemma1"]


def test_the_warning_on_construction_points_at_the_caller(incline):
    bad = pp.Gains(ke=1.0, ka=1.0, ku=-1.0, KP=1.0, KI=1.0, KD=0.0)  # Lemma 1 fails, A7 too
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pp.PIDPBC(incline, bad, np.zeros(2))
    found = [w for w in caught if issubclass(w.category, pp.GainWarning)]
    assert found, [str(w.message) for w in caught]
    assert Path(found[0].filename).name == Path(__file__).name


def test_a_singular_law_at_q_star_is_refused_by_the_gain_room(ctrl):
    """gains.require_well_posed: det K(q_u*) at or below SINGULAR_GAIN_TOLERANCE |k_e|^m is a
    GainError naming det K(q_u*); the filtered derivative, which inverts no K, is let be."""
    gains.require_well_posed(ctrl)  # the Sec. 6.2 gains: well-posed

    class Singular:  # what the check reads of a controller, with det K(q_u*) = 0
        derivative, q_star, gains, robot = "exact", ctrl.q_star, ctrl.gains, ctrl.robot

        def det_gain(self, q):
            return 0.0

    with pytest.raises(pp.GainError, match=r"det K\(q_u\*\) = 0: .*\(A5 fails\)"):
        gains.require_well_posed(Singular())
    Singular.derivative = "filtered"
    gains.require_well_posed(Singular())


def _tick_by_hand(c, q, v, xi, T, memory):
    """The sampled-data update of the paper composed of public pieces: y_d, Tustin's rule on
    z1, the filter's Tustin update, and the torque at the updated states."""
    m = c.robot.m
    y = c.y_d(q, v)
    z1 = xi[:m] if c.form == "integrator" else c.initial_integrator(q)
    z2 = xi[-m:] if c.derivative == "filtered" else None
    if memory is not None:
        if c.form == "integrator":
            z1 = z1 + 0.5 * T * (memory + y)
        if z2 is not None:
            a = 0.5 * c.filter_b * T
            z2 = ((1 - a) * z2 + a * (memory + y)) / (1 + a)
    tau = c.torque(q, v, z1, z2)
    kept = ([z1] if c.form == "integrator" else []) + ([] if z2 is None else [z2])
    return tau, (np.concatenate(kept) if kept else np.zeros(0)), y


@pytest.mark.parametrize("derivative", ["exact", "filtered"])
@pytest.mark.parametrize("form", ["integrator", "static"])
def test_the_sampled_tick_is_the_papers_update(incline, derivative, form):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.GainWarning)  # the filtered Sec. 6.2 gains warn
        c = pp.PIDPBC(incline, pp.SEC_6_2.gains, np.zeros(2), derivative=derivative)
    c = c.with_form(form)
    q, v = np.array([0.2, -0.1]), np.array([0.3, 0.05])
    xi = c.initial_state(q, v) + 0.01
    T = 1e-3
    for memory in (None, np.array([0.4])):
        got = c.sampled_update(q, v, xi, T, memory)
        want = _tick_by_hand(c, q, v, xi, T, memory)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=TOL, atol=TOL)
    assert c.stop_margin(q, v, xi) == pytest.approx(
        c.det_gain(q) if derivative == "exact" else np.nan, rel=1e-12, nan_ok=True
    )
