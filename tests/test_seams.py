"""The public seams: Robot's surface for the controller and engine, one validator, one report.

Each public accessor is compared with an independent way of computing the same quantity
(Pinocchio's own calls in Pinocchio's order, the robot's checked methods), the caller's
``pinocchio.Model`` is shown unchanged, the springs immutable, and the two check reports
shown to share one form.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

import pidpbc_pin as pp
from pidpbc_pin import validation
from pidpbc_pin.reports import AssumptionResult, CheckReport
from pidpbc_pin.robot import DynamicTerms, joint_ids, symmetrize_upper

GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
#: The same floating-point operations in another order: rounding only.
ROUNDING = 1e-12


def _permuted_spring_robot():
    """The inclined cart-pendulum (the actuated cart is the pendulum's parent, so q's order
    is not Pinocchio's) with springs on both joints: every permutation and spring branch."""
    base = pp.load_model("cart_pendulum_incline")
    return pp.Robot.from_model(
        base.model,
        list(base.actuated_joints),
        springs={c: (2.0 + i, 0.1 * i) for i, c in enumerate(base.coordinate_names)},
    )


# ---------------------------------------------------------------------------- Robot surface
@pytest.mark.parametrize("make", [lambda: pp.load_model("overhead_crane"), _permuted_spring_robot])
def test_terms_equal_the_checked_methods(make):
    robot = make()
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, v = rng.uniform(-1, 1, robot.n), rng.uniform(-2, 2, robot.n)
        t = robot.terms(q, v)
        assert isinstance(t, DynamicTerms)
        np.testing.assert_allclose(t.M, robot.mass_matrix(q), rtol=ROUNDING, atol=0)
        np.testing.assert_allclose(t.C, robot.coriolis_matrix(q, v), rtol=ROUNDING, atol=0)
        np.testing.assert_allclose(
            t.grad_V, robot.potential_gradient(q), rtol=ROUNDING, atol=ROUNDING
        )
        np.testing.assert_allclose(
            t.coupling, robot.coupling_matrix(q), rtol=ROUNDING, atol=ROUNDING
        )


def test_pinocchio_terms_are_pinocchios_order_and_map_back():
    robot = _permuted_spring_robot()
    idx = robot.velocity_index
    assert robot.tangent_index is not None  # the orders differ
    np.testing.assert_array_equal(idx[robot.tangent_index], np.arange(robot.n))
    q = np.array([0.3, -0.7])
    v = np.array([1.1, 0.4])
    Mu, C, gp, spring = (np.array(x) for x in robot.pinocchio_terms(q, v))
    # independently: Pinocchio called on the tangent-order vectors
    qp = pin.integrate(robot.model, pin.neutral(robot.model), robot.to_tangent(q))
    np.testing.assert_array_equal(np.triu(Mu), np.triu(pin.crba(robot.model, robot.data, qp)))
    M = symmetrize_upper(Mu)[np.ix_(idx, idx)]
    np.testing.assert_allclose(M, robot.mass_matrix(q), rtol=ROUNDING)
    np.testing.assert_allclose(gp[idx] + spring, robot.potential_gradient(q), rtol=ROUNDING)
    np.testing.assert_allclose(spring, robot.spring_stiffness * (q - robot.spring_rest))
    np.testing.assert_allclose(C[np.ix_(idx, idx)], robot.coriolis_matrix(q, v), rtol=ROUNDING)


def test_generalized_forward_dynamics_matches_forward_dynamics():
    robot = _permuted_spring_robot()
    q, v, tau = np.array([0.2, 0.5]), np.array([-0.3, 0.8]), np.array([0.7])
    force = np.zeros(robot.n)
    force[robot.s :] = tau
    qdd = robot.generalized_forward_dynamics(q, v, force)
    np.testing.assert_allclose(qdd, robot.forward_dynamics(q, v, tau), rtol=ROUNDING)
    # M qdd + C v + grad V = G tau, from the checked methods
    lhs = robot.mass_matrix(q) @ qdd + robot.coriolis_matrix(q, v) @ v
    np.testing.assert_allclose(lhs + robot.potential_gradient(q), force, atol=1e-10)


def test_symmetrize_upper_on_one_matrix_and_a_stack():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((3, 4, 4))
    S = symmetrize_upper(np.triu(A) + np.tril(rng.standard_normal((3, 4, 4)), -1))
    for k in range(3):
        np.testing.assert_array_equal(S[k], symmetrize_upper(np.triu(A[k])))
        np.testing.assert_array_equal(S[k], S[k].T)
        np.testing.assert_array_equal(np.triu(S[k]), np.triu(A[k]))


def test_joint_ids_and_position_limits(crane):
    ids = joint_ids(crane.model)
    assert set(ids) == set(crane.joint_names) and 0 not in ids.values()
    lo, hi = crane.position_limits()
    dlo, dhi = crane.default_domain()
    limited = np.isfinite(lo)
    np.testing.assert_array_equal(dlo[limited], lo[limited])
    np.testing.assert_array_equal(dhi[limited], hi[limited])
    assert np.all(np.isfinite(dlo)) and np.all(dlo < dhi)


def test_check_vector_fast_path_and_errors(incline):
    x = np.array([0.1, 0.2])
    assert incline.check_vector(x) is x  # no copy on the hot path
    with pytest.raises(
        pp.ConfigurationError,
        match=r"v must be 2 finite numbers in the order "
        r"\('pendulum', 'cart'\), got str '0 0'",
    ):
        incline.check_vector("0 0", "v")
    with pytest.raises(pp.ConfigurationError, match=r"q has non-finite entries .* at cart"):
        incline.check_vector([0.0, np.inf])
    with pytest.raises(pp.ConfigurationError, match=r"tau must be 1 finite numbers, not bools"):
        incline.check_vector([True], "tau", 1)


# ---------------------------------------------------------------------------- constructors
def test_the_callers_model_is_never_mutated(incline):
    model = pin.Model(incline.model)
    before = np.array(model.gravity.linear)
    robot = pp.Robot(model, ["cart"], gravity=(0.0, 0.0, -1.62))
    np.testing.assert_array_equal(model.gravity.linear, before)
    np.testing.assert_allclose(robot.gravity, (0.0, 0.0, -1.62))
    assert robot.model is not model
    moon = pp.Robot.from_model(model, ["cart"], gravity=(0.0, 0.0, -1.62))
    np.testing.assert_array_equal(model.gravity.linear, before)
    # the lower gravity is in the dynamics: grad V scales with |g|
    q = np.array([0.4, 0.1])
    np.testing.assert_allclose(
        moon.potential_gradient(q), incline.potential_gradient(q) * 1.62 / 9.81, rtol=1e-12
    )


def test_springs_are_read_only_after_construction():
    robot = _permuted_spring_robot()
    name = robot.coordinate_names[0]
    with pytest.raises(TypeError):
        robot.springs[name] = pp.Spring(99.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.springs[name].stiffness = 99.0
    with pytest.raises(ValueError, match="read-only"):
        robot.spring_stiffness[0] = 99.0
    assert dict(robot.springs) == {
        c: pp.Spring(2.0 + i, 0.1 * i) for i, c in enumerate(robot.coordinate_names)
    }


def test_joint_kinds_come_from_pinocchios_joint_types():
    model = pin.Model()
    inertia = pin.Inertia(1.0, np.array([0.0, 0.0, 0.3]), np.diag([0.1, 0.1, 0.1]))
    j1 = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slide")
    model.appendBodyToJoint(j1, inertia, pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRUBY(), pin.SE3.Identity(), "spin")
    model.appendBodyToJoint(j2, inertia, pin.SE3.Identity())
    j3 = model.addJoint(
        j2, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])), pin.SE3.Identity(), "tilt"
    )
    model.appendBodyToJoint(j3, inertia, pin.SE3.Identity())
    robot = pp.Robot.from_model(model, ["slide"])
    kinds = dict(zip(robot.coordinate_names, robot.joint_kinds, strict=True))
    assert kinds == {"spin": "continuous", "tilt": "revolute", "slide": "prismatic"}
    assert robot.has_continuous_joints and model.nq == model.nv + 1
    helical = pin.Model()
    jh = helical.addJoint(0, pin.JointModelHX(0.1), pin.SE3.Identity(), "screw")
    helical.appendBodyToJoint(jh, inertia, pin.SE3.Identity())
    jp = helical.addJoint(jh, pin.JointModelRX(), pin.SE3.Identity(), "arm")
    helical.appendBodyToJoint(jp, inertia, pin.SE3.Identity())
    with pytest.raises(pp.URDFError, match="'screw' .* neither revolute nor prismatic"):
        pp.Robot.from_model(helical, ["arm"])


def test_construction_steps_are_named_and_the_class_check_still_raises(incline):
    ctrl = pp.PIDPBC(incline, GAINS, [0.0, 0.0])
    assert ctrl.report is not None and ctrl.report.samples == 64
    assert ctrl.check_class() is ctrl.report  # reused, not re-run
    unchecked = pp.PIDPBC(incline, GAINS, [0.0, 0.0], check_class=False)
    assert unchecked.report is None
    np.testing.assert_array_equal(unchecked.coupling_potential_star, np.zeros(1))
    assert unchecked.coupling_potential_star.flags.writeable is False
    np.testing.assert_allclose(unchecked.potential_slope, incline.potential_gradient([0, 0])[1:])
    dp = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    with pytest.raises(pp.NotInClassError):
        pp.PIDPBC(dp, GAINS, [0.0, 0.0])


def test_output_matrix_is_y_d_matrix(incline):
    ctrl = pp.PIDPBC(incline, GAINS, [0.0, 0.0])
    q, v = np.array([0.3, -0.2]), np.array([0.5, 1.5])
    Gam = GAINS.output_matrix(incline.coupling_matrix(q))
    np.testing.assert_allclose(Gam @ v, ctrl.y_d(q, v), rtol=ROUNDING)
    # yd1 written out: ka qdot_a + (ka - ku) m_aa^-1 m_au qdot_u
    m_uu, m_au, m_aa = incline.mass_blocks(q)
    direct = GAINS.ka * v[1:] + (GAINS.ka - GAINS.ku) * np.linalg.solve(m_aa, m_au @ v[:1])
    np.testing.assert_allclose(Gam @ v, direct, rtol=ROUNDING)


# ---------------------------------------------------------------------------- one report type
def test_both_reports_share_one_form(incline):
    ctrl = pp.PIDPBC(incline, GAINS, [0.0, 0.0])
    reports = [pp.check_assumptions(incline, samples=8), ctrl.check_gains(samples=8)]
    for rep in reports:
        assert isinstance(rep, CheckReport)
        d = json.loads(json.dumps(rep.to_dict(), allow_nan=False))
        assert d["coordinate_names"] == ["pendulum", "cart"] and "coordinates" not in d
        assert [r["name"] for r in d["results"]] == [r.name for r in rep]
        assert len(rep) == len(rep.results) and rep[rep.results[0].name] is rep.results[0]
        text = str(rep)
        for col in ("assumption", "holds", "residual", "tolerance", "worst q", "message"):
            assert col in text
        assert "8 seeded samples" in text and "not a proof" in text
        page = rep._repr_html_()
        assert page.count("<tr>") == 1 + len(rep) and page.rstrip().endswith("</div>")
    assert reports[0].to_dict()["in_class"] is True
    assert reports[1].to_dict()["lyapunov_stable"] == reports[1].lyapunov_stable


def test_gain_report_raises_for_a_failed_condition(incline):
    # the Sec. 6.2 gains meet A5 and A7 on the operating range only, not on the whole
    # default domain (test_controller.py::test_check_gains_on_the_paper_example)
    ctrl = pp.PIDPBC(incline, GAINS, [0.0, 0.0])
    rep = ctrl.check_gains(samples=64)
    assert not rep.lyapunov_stable
    with pytest.raises(pp.GainError, match="gain condition A[57] fails"):
        rep.raise_if_not_stable()


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("results", ("A1",), r"results=...\) must be a tuple of AssumptionResult"),
        ("samples", 2.5, r"samples=...\) must be an integer"),
        ("domain", None, r"domain=...\) must be a pair"),
        ("coordinate_names", "pendulum", r"coordinate_names=...\) must be a tuple"),
    ],
)
def test_reports_refuse_garbage_fields(incline, field, value, match):
    rep = pp.check_assumptions(incline, samples=4)
    kwargs = {f.name: getattr(rep, f.name) for f in dataclasses.fields(rep)}
    kwargs[field] = value
    with pytest.raises(pp.ConfigurationError, match=match):
        pp.AssumptionReport(**kwargs)
    assert isinstance(rep.results[0], AssumptionResult)


# ---------------------------------------------------------------------------- one validator
def test_one_sample_cap_and_one_message(incline):
    ctrl = pp.PIDPBC(incline, GAINS, [0.0, 0.0])
    too_many = validation.MAX_SAMPLES + 1
    msg = rf"samples = {too_many} exceeds the limit MAX_SAMPLES = {validation.MAX_SAMPLES}"
    for call in (
        lambda: pp.check_assumptions(incline, samples=too_many),
        lambda: ctrl.check_gains(samples=too_many),
        lambda: pp.region_of_attraction(ctrl, samples=too_many),
    ):
        with pytest.raises(pp.ConfigurationError, match=msg):
            call()


@pytest.mark.parametrize("bad", [10**400, "1e-3", True, 1.0, 0.0])
def test_tolerances_share_one_check(incline, bad):
    with pytest.raises(
        pp.ConfigurationError,
        match=r"assumption_tol must be a relative "
        r"tolerance, a number in \(0, 1\)",
    ):
        pp.PIDPBC(incline, GAINS, [0.0, 0.0], assumption_tol=bad)
    with pytest.raises(pp.ConfigurationError, match=r"tolerance must be a relative tolerance"):
        pp.check_assumptions(incline, samples=4, tolerance=bad)
