"""The recorded signals of a run, evaluated for all samples at once (``PIDPBC.signal_batch``).

Each signal against the per-sample method that defines it, sample by sample, on every
bundled model: continuous and sampled-data runs, with and without cancellation of V_a
(Prop. 3 and 4 of Romero et al. 2018), the filtered derivative (eq. (17) [appdif]), the
static form (eq. (24) [z11]) and a plant with torque limits, a disturbance and URDF damping;
the batch against the NumPy oracle of the law (tests/law_oracle.py); and the Pinocchio calls
counted: one pass a sample, and none for a signal that is not read.
"""

from __future__ import annotations

import warnings

import law_oracle as oracle
import numpy as np
import pinocchio as pin
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _diagnostics, _mapped, law
from pidpbc_pin._diagnostics import SignalBatch

# The gains here are chosen for the identities tested, not to stabilise q*: many fail A7 or
# leave a pole in the right half plane, which PIDPBC(...) reports as a GainWarning (that
# warning is tested in test_outcomes.py).
pytestmark = pytest.mark.filterwarnings("ignore::pidpbc_pin.errors.GainWarning")

#: batch value against the per-sample definition, relative to the signal's largest
#: magnitude over the run (the same numbers in another order of floating-point operations)
TOL_SIGNAL = 1e-12
#: the batch against the NumPy oracle of the law, relative to the largest magnitude
TOL_ORACLE = 1e-12

GAINS = {
    "cart_pendulum_incline": pp.SEC_6_2.gains,
    "overhead_crane": pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07),
    "inertia_wheel_pendulum": pp.Gains(ke=0.5, ka=0.5, ku=-20.0, KP=0.4, KI=2.0, KD=0.02),
}
#: gains with det K(q*) != 0 for the other models (the checks need no stability)
OTHER_GAINS = pp.Gains(ke=2.0, ka=3.0, ku=-7.0, KP=1.0, KI=2.0, KD=0.3)
MODELS = list(pp.bundled_models())
CASES = ["cancel", "no cancel", "sampled", "filtered", "static", "limited plant"]
LIMIT, DISTURBANCE, DAMPING = 0.5, 0.05, 0.02


def _damped(robot):
    """The robot with URDF damping on every joint (applied by the engine: D qdot)."""
    xml = robot.urdf_xml
    for name in robot.coordinate_names:
        head = xml.index(f'<joint name="{name}" ')
        end = xml.index(">", head) + 1
        xml = xml[:end] + f'\n    <dynamics damping="{DAMPING}"/>' + xml[end:]
    actuated = list(robot.coordinate_names[robot.s :])
    return pp.Robot.from_urdf(xml, actuated=actuated, springs=_springs(robot))


def _springs(robot):
    if not robot.has_springs:
        return None
    return {
        c: (float(k), float(r))
        for c, k, r in zip(
            robot.coordinate_names, robot.spring_stiffness, robot.spring_rest, strict=True
        )
        if k != 0.0
    }


def _run(name, case):
    robot = pp.load_model(name)
    if case == "limited plant":
        robot = _damped(robot)
        assert np.all(robot.damping_coefficients == DAMPING)
    q_star = np.zeros(robot.n)
    q_star[robot.s :] = 0.1
    ctrl = pp.PIDPBC(
        robot,
        GAINS.get(name, OTHER_GAINS),
        q_star,
        cancel_potential=case != "no cancel",
        derivative="filtered" if case == "filtered" else "exact",
    )
    kw = {
        "sampled": {"feedback": pp.Feedback(control_period=2e-3)},
        "static": {"feedback": pp.Feedback(form="static")},
        "limited plant": {
            "torque_limits": np.full(robot.m, LIMIT),
            "physics": pp.Physics(disturbance=np.full(robot.m, DISTURBANCE)),
        },
    }.get(case, {})
    q0 = q_star.copy()
    q0[: robot.s] += 0.1
    q0[robot.s :] -= 0.1
    q2 = q_star.copy()
    q2[robot.s :] += 0.05
    # the filtered derivative with these gains has a fast unstable mode (check_gains says so)
    t_final = 0.1 if case == "filtered" else 0.4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # joint limits, gain warnings: not the point here
        tr = pp.simulate(
            ctrl,
            q0,
            t_final=t_final,
            solver=pp.Solver(n_out=21),
            setpoints=[(t_final / 2, q2)],
            **kw,
        )
    return robot, tr, kw


def _coupling(ck, seg, period):
    """V_N(q_u) at the samples of a segment as the run has it (integrated, not quadrature)."""
    g, s = ck.gains, ck.robot.s
    if ck.form == "static":  # z1 = eq. (24) [z11] at the integrated V_N
        dq = seg.q[:, s:] - ck.q_star[s:]
        return (seg.z1 - ck.z1_equilibrium - g.ka * dq) / (g.ka - g.ku) + ck.coupling_potential_star
    return _diagnostics._coupling_potential(ck, seg.q, seg.xi, None, period)


def _reference(robot, tr, kw):
    """Every signal from the per-sample methods that define it."""
    names = ("tau", "qdd", "u", "y_d", "K", "det_K", "H_d", "U")
    ref = {k: [] for k in names}
    s, m = robot.s, robot.m
    controllers = [tr.controller, tr.controller.with_setpoint(tr.q_star[-1])]
    row = 0
    for i, seg in enumerate(tr.segments()):
        ck = controllers[i]
        g = ck.gains
        VN = _coupling(ck, seg, tr.control_period or 0.0)
        for k in range(len(seg)):
            q, v, xi = seg.q[k], seg.v[k], seg.xi[k]
            if tr.control_period:  # the held torque of the tick
                tau = tr.tau[row]
            else:
                z1 = xi[:m] if ck.form == "integrator" else ck.initial_integrator(q)
                z2 = xi[-m:] if ck.derivative == "filtered" else None
                limit = kw.get("torque_limits", np.inf)
                tau = np.clip(ck.torque(q, v, z1, z2), -limit, limit)
            ref["tau"].append(tau)
            force = np.zeros(robot.n)
            force[s:] = tau + (kw["physics"].disturbance if "physics" in kw else 0.0)
            force -= robot.damping_coefficients * v
            ref["qdd"].append(robot.generalized_forward_dynamics(q, v, force))
            ref["u"].append(ck.input_u(q, tau))
            ref["y_d"].append(ck.y_d(q, v))
            ref["K"].append(ck.nonlinear_gain(q))
            ref["det_K"].append(ck.det_gain(q))
            # H_d = 1/2 qdot^T M_d qdot + V_d with V_N of the run (eq. (33) [tilhd], (34) [vdph])
            w = g.ka * (q[s:] - ck.q_star[s:]) + (g.ka - g.ku) * (
                VN[k] - ck.coupling_potential_star
            )
            V_d = g.ke * g.ku * robot.unactuated_potential(q[:s]) + 0.5 * w @ ck.KI @ w
            ref["H_d"].append(0.5 * v @ ck.desired_inertia(q) @ v + V_d)
            U = ck.storage(q, v, tr.z1[row])  # eq. (28) [u]; V_0 = s_a^T V_N by quadrature
            if not ck.cancel_potential:
                quad = robot.coupling_potential(q[:s])
                U += g.ke * (g.ka - g.ku) * ck.potential_slope @ (VN[k] - quad)
            ref["U"].append(U)
            row += 1
    return {k: np.array(v) for k, v in ref.items()}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", MODELS)
def test_batch_signals_are_the_per_sample_definitions(name, case):
    robot, tr, kw = _run(name, case)
    assert len(tr) >= 5, (name, case, tr.message)
    ref = _reference(robot, tr, kw)
    for key, expected in ref.items():
        got = getattr(tr, key)
        assert got.shape == expected.shape, (name, case, key)
        assert np.array_equal(np.isnan(got), np.isnan(expected)), (name, case, key)
        scale = np.nanmax(np.abs(expected))
        err = np.nanmax(np.abs(got - expected))
        assert err <= TOL_SIGNAL * scale, (name, case, key, err / scale)
    if case == "limited plant" and name != "cart_pole":  # the cart-pole stays below the limit
        assert tr.torque_saturation.count > 0, (name, "the limits never clipped")


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("cancel", [True, False])
def test_the_batch_is_the_oracle(name, cancel):
    """tau, K, det K, y_d and the acceleration under a force at 40 seeded states against
    the NumPy oracle (K, S and y_d as the paper writes them, pin.aba for the acceleration)."""
    robot = pp.load_model(name)
    ctrl = pp.PIDPBC(robot, GAINS.get(name, OTHER_GAINS), np.zeros(robot.n), cancel)
    g, KP, KI, KD = ctrl.gains, ctrl.KP, ctrl.KI, ctrl.KD
    rng = np.random.default_rng(3)
    N = 40
    q = rng.uniform(-0.4, 0.4, (N, robot.n))
    v = rng.normal(0.0, 0.5, (N, robot.n))
    z1 = rng.normal(0.0, 0.3, (N, robot.m))
    force = rng.normal(0.0, 1.0, (N, robot.m))
    b = SignalBatch(ctrl, q, v, z1)
    got = {"tau": b.torque(), "qdd": b.acceleration(force), **b.values(("K", "det_K", "y_d"), None)}
    want: dict[str, list] = {k: [] for k in got}
    for k in range(N):
        tau, det, yd = oracle.torque(robot, g, KP, KI, KD, q[k], v[k], z1[k], cancel)
        T = oracle.terms(robot, g.ke, g.ka, g.ku, KD, q[k], v[k], cancel)
        for key, val in (
            ("tau", tau), ("det_K", det), ("y_d", yd), ("K", T.K),
            ("qdd", robot.forward_dynamics(q[k], v[k], force[k])),
        ):  # fmt: skip
            want[key].append(val)
    for key, val in want.items():
        expected = np.array(val)
        err = np.abs(got[key] - expected).max()
        assert err <= TOL_ORACLE * max(np.abs(expected).max(), 1.0), (name, cancel, key, err)


def test_the_recorded_torque_is_the_law_of_the_run():
    """The batch evaluates the law of the run: tau against ctrl.torque at every sample."""
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    tr = pp.simulate(ctrl, pp.SEC_6_2.q0, t_final=1.0, solver=pp.Solver(n_out=51))
    expected = np.array([ctrl.torque(q, v, z) for q, v, z in zip(tr.q, tr.v, tr.z1, strict=True)])
    assert np.abs(tr.tau - expected).max() <= TOL_ORACLE * np.abs(expected).max()


class _Counter:
    """Counts the calls of some Pinocchio functions while patched in."""

    NAMES = ("crba", "computeCoriolisMatrix", "computeGeneralizedGravity", "computePotentialEnergy")

    def __init__(self, monkeypatch):
        self.count = dict.fromkeys(self.NAMES, 0)
        for name in self.NAMES:
            monkeypatch.setattr(pin, name, self._wrap(name, getattr(pin, name)))

    def _wrap(self, name, fn):
        def counted(*args):
            self.count[name] += 1
            return fn(*args)

        return counted

    def take(self):
        out, self.count = self.count, dict.fromkeys(self.NAMES, 0)
        return out


def _read(tr, *names):
    for name in names:
        getattr(tr, name)


def test_one_pass_of_pinocchio_calls_a_sample_and_none_for_signals_not_read(monkeypatch):
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2), cancel_potential=False)
    tr = pp.simulate(
        ctrl, pp.SEC_6_2.q0, t_final=2.0, solver=pp.Solver(n_out=101), setpoints=[(1.0, [-0.3])]
    )
    N = len(tr)
    counter = _Counter(monkeypatch)
    _read(tr, "K", "y_d", "det_K")  # M and grad V only
    assert counter.take() == dict(zip(_Counter.NAMES, (N, 0, N, 0), strict=True))
    _read(tr, "tau", "qdd", "u")  # the Coriolis matrix, once a sample; tau and qdd share it
    assert counter.take() == dict(zip(_Counter.NAMES, (0, N, 0, 0), strict=True))
    # V_u and V_a a sample (and V(0, 0) once a segment), V_N(q_u) at each segment's start
    _read(tr, "H_d", "U", "z1", "z2")
    calls = counter.take()
    assert calls["computePotentialEnergy"] == 2 * N + 2
    assert calls["computeCoriolisMatrix"] == calls["computeGeneralizedGravity"] == 0
    assert calls["crba"] <= 2 * (sum(pp.robot.COUPLING_NODES) + 1)  # two quadratures
    assert not tr.diagnostics_pending


def test_reading_tau_alone_computes_no_energy(monkeypatch):
    robot = pp.load_model("overhead_crane")
    ctrl = pp.PIDPBC(robot, GAINS["overhead_crane"], np.zeros(4))
    tr = pp.simulate(
        ctrl, np.array([0.3, -0.2, -0.5, 0.4]), t_final=1.0, solver=pp.Solver(n_out=31)
    )
    counter = _Counter(monkeypatch)
    _read(tr, "tau")
    N = len(tr)
    assert counter.take() == dict(zip(_Counter.NAMES, (N, N, N, 0), strict=True))
    assert tr.diagnostics_pending and "H_d" not in tr.__dict__ and "qdd" not in tr.__dict__


class _Delegate:
    """A controller of the protocol with ``diagnostics`` but no ``signal_batch``."""

    def __init__(self, ctrl):
        self.inner = ctrl
        self.robot, self.q_star, self.state_size = ctrl.robot, ctrl.q_star, ctrl.state_size

    def initial_state(self, q0, v0):
        return self.inner.initial_state(q0, v0)

    def control(self, q, v, xi):
        return self.inner.control(q, v, xi)

    def diagnostics(self, q, v, xi, tau, aux, period):
        return self.inner.diagnostics(q, v, xi, tau, aux, period)


def test_a_controller_with_diagnostics_only_gets_the_same_signals():
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    a = pp.simulate(ctrl, pp.SEC_6_2.q0, t_final=1.0, solver=pp.Solver(n_out=21))
    b = pp.simulate(_Delegate(ctrl), pp.SEC_6_2.q0, t_final=1.0, solver=pp.Solver(n_out=21))
    # the same motion: PIDPBC's fused field takes qdd from the LU factors of M, the
    # delegate's loop from pin.aba (the two agree to rounding, ~1e-15 a step)
    assert a.nfev == b.nfev
    assert np.abs(a.q - b.q).max() <= 1e-12 * np.abs(b.q).max()
    for key in ("tau", "qdd", "u", "z1", "y_d", "K", "det_K", "H_d", "U"):
        x, y = getattr(a, key), getattr(b, key)
        assert np.abs(x - y).max() <= TOL_SIGNAL * np.abs(y).max(), key
    assert a.z2 is None and b.z2 is None


def test_batch_of_no_samples_is_empty():
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    b = SignalBatch(ctrl, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 1)))
    assert b.torque().shape == (0, 1)
    assert b.acceleration(np.zeros((0, 1))).shape == (0, 2)
    values = b.values(_diagnostics.NAMES, np.zeros((0, 1)))
    assert values["K"].shape == (0, 1, 1) and values["H_d"].shape == (0,)
    assert values["z2"] is None


@pytest.mark.parametrize("name", MODELS)
def test_coupling_potentials_at_once_are_the_quadrature_per_point(name):
    robot = pp.load_model(name)
    q_u = np.random.default_rng(5).uniform(-0.6, 0.6, (25, robot.s))
    q_u[4] = 0.0
    got = _diagnostics.coupling_potentials(robot, q_u)
    expected = np.array([robot.coupling_potential(x) for x in q_u]).reshape(got.shape)
    assert np.all(got[4] == 0.0)
    assert np.abs(got - expected).max() <= TOL_SIGNAL * np.abs(expected).max(), name


def test_coupling_potentials_fall_back_to_the_adaptive_quadrature(monkeypatch):
    """Where the two Gauss-Legendre rules disagree (here: a zero tolerance), the point goes
    to Robot.coupling_potential."""
    robot = pp.load_model("overhead_crane")
    q_u = np.random.default_rng(6).uniform(-0.5, 0.5, (6, robot.s))
    calls = []
    per_point = robot.coupling_potential

    def counted(x, **kw):
        calls.append(x)
        return per_point(x, **kw)

    monkeypatch.setattr(pp.robot, "COUPLING_EPSABS", 0.0)
    monkeypatch.setattr(pp.robot, "COUPLING_EPSREL", 0.0)
    monkeypatch.setattr(robot, "coupling_potential", counted)
    got = _diagnostics.coupling_potentials(robot, q_u)
    assert len(calls) >= 1
    expected = np.array([per_point(x) for x in q_u])
    assert np.abs(got - expected).max() <= TOL_SIGNAL * np.abs(expected).max()


def test_signals_read_together_are_kept_and_cost_no_second_evaluation(monkeypatch):
    """y_d brings K and det_K, H_d brings U and z1: the trajectory keeps them, and reading
    them afterwards makes no Pinocchio call."""
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    tr = pp.simulate(
        ctrl, pp.SEC_6_2.q0, t_final=2.0, solver=pp.Solver(n_out=101), setpoints=[(1.0, [-0.3])]
    )
    counter = _Counter(monkeypatch)
    _read(tr, "y_d")
    assert {"y_d", "K", "det_K"} <= set(tr.__dict__) and "H_d" not in tr.__dict__
    _read(tr, "H_d")
    assert {"H_d", "U", "z1"} <= set(tr.__dict__) and "tau" not in tr.__dict__
    counter.take()
    _read(tr, "K", "det_K", "U", "z1")
    assert counter.take() == dict.fromkeys(_Counter.NAMES, 0)
    # and the same values as read one by one on a fresh run
    fresh = pp.simulate(
        ctrl, pp.SEC_6_2.q0, t_final=2.0, solver=pp.Solver(n_out=101), setpoints=[(1.0, [-0.3])]
    )
    for name in ("U", "det_K", "z1", "K", "y_d", "H_d"):
        np.testing.assert_array_equal(getattr(fresh, name), getattr(tr, name), err_msg=name)


def test_a_segment_is_read_through_a_slice_of_the_records():
    from pidpbc_pin.simulation.assemble import _rows

    seg = np.array([0, 0, 0, 1, 1, 2])
    assert _rows(seg, 0) == slice(0, 3) and _rows(seg, 1) == slice(3, 5)
    assert _rows(seg, 2) == slice(5, 6) and _rows(seg, 3) == slice(6, 6)  # no sample


def test_pinocchio_results_join_into_one_array_as_concatenate_does():
    rng = np.random.default_rng(7)
    parts = [rng.normal(size=(3, 3)) for _ in range(5)]
    got = _mapped.stack(parts, (5, 3, 3))
    np.testing.assert_array_equal(got, np.concatenate(parts).reshape(5, 3, 3))
    assert got.flags.writeable and got.dtype == np.float64
    fortran = [np.asfortranarray(p) for p in parts]  # not C-contiguous: concatenate instead
    np.testing.assert_array_equal(_mapped.stack(fortran, (5, 3, 3)), got)
    assert _mapped.stack([], (0, 3, 3)).shape == (0, 3, 3)


def test_the_law_s_solve_solves_each_system_and_flags_only_exact_zero_pivots():
    law.load()
    rng = np.random.default_rng(8)
    A = rng.normal(size=(4, 3, 3))
    A[1] = [[0.0, 1.0, 2.0], [1.0, 0.0, 1.0], [2.0, 1.0, 0.0]]  # a zero first pivot: swapped
    A[2, :, 0] = 0.0  # singular: an exact zero pivot
    A[3] = np.diag([1e-200, 1e-200, 2.0])  # det underflows to 0, yet the system is regular
    B = rng.normal(size=(4, 3, 2))
    a, x = A.copy(), B.copy()
    det = np.array([law.solve(a[k], x[k]) for k in range(4)])
    for k in (0, 1, 3):
        expected = np.linalg.solve(A[k], B[k])
        assert np.abs(x[k] - expected).max() <= 1e-12 * np.abs(expected).max(), k
    for k in (0, 1):
        assert abs(det[k] - np.linalg.det(A[k])) <= 1e-12 * abs(np.linalg.det(A[k])), k
    assert det[2] == 0.0 and np.all(np.isnan(x[2]))
    assert det[3] == 0.0 and np.all(np.isfinite(x[3]))


def test_segment_pieces_join_over_all_samples_with_nan_where_none():
    from pidpbc_pin.simulation.assemble import _join

    a, b = np.arange(6.0).reshape(3, 2), -np.arange(4.0).reshape(2, 2)
    tiled = _join(5, [(slice(0, 3), a), (slice(3, 5), b)], (2,))
    np.testing.assert_array_equal(tiled, np.vstack([a, b]))
    gap = _join(6, [(slice(0, 3), a), (slice(4, 6), b)], (2,))  # row 3: no segment
    np.testing.assert_array_equal(gap[[0, 1, 2, 4, 5]], np.vstack([a, b]))
    assert np.all(np.isnan(gap[3]))
    indexed = _join(5, [(np.array([0, 2, 4]), a), (np.array([1, 3]), b)], (2,))
    np.testing.assert_array_equal(indexed[[0, 2, 4]], a)
    np.testing.assert_array_equal(indexed[[1, 3]], b)


@pytest.mark.parametrize("name", MODELS)
def test_crba_with_its_default_convention_given_is_crba_bit_for_bit(name):
    """The read calls pin.crba with its default (LOCAL) convention spelled out: the same
    function, so the same bytes as the plain call, at every sample."""
    robot = pp.load_model(name)
    assert _mapped.CRBA_LAST == (pin.Convention.LOCAL,)  # the path taken on Pinocchio 3+
    rng = np.random.default_rng(9)
    rows = [robot.configuration_unchecked(x) for x in rng.uniform(-1.0, 1.0, (20, robot.n))]
    got = _mapped.crba_calls(robot.model, robot.data, rows)
    for q, M in zip(rows, got, strict=True):
        expected = pin.crba(robot.model, robot.data, q)
        assert M.dtype == expected.dtype and M.tobytes() == expected.tobytes(), name


@pytest.mark.parametrize("name", MODELS)
def test_coupling_potentials_of_nonzero_points_are_those_beside_a_zero_point(name):
    """Every point nonzero (the direct return of the quadrature) gives, bit for bit, the
    values of the same points with a zero point among them (the gathered rows), as a fresh
    C-contiguous (N, m) array."""
    robot = pp.load_model(name)
    q_u = np.random.default_rng(10).uniform(-0.6, 0.6, (7, robot.s))
    got = _diagnostics.coupling_potentials(robot, q_u)
    with_zero = _diagnostics.coupling_potentials(robot, np.insert(q_u, 3, 0.0, axis=0))
    assert got.shape == (7, robot.m) and got.flags.c_contiguous and got.flags.writeable
    assert np.all(with_zero[3] == 0.0)
    assert np.delete(with_zero, 3, axis=0).tobytes() == got.tobytes(), name
    one = _diagnostics.coupling_potentials(robot, q_u[:1])  # the read's call at a segment start
    expected = robot.coupling_potential(q_u[0])
    assert one.shape == (1, robot.m)
    assert np.abs(one[0] - expected).max() <= TOL_SIGNAL * np.abs(expected).max()
