"""``IDAPBC``: total energy shaping for underactuation degree one, from any URDF.

The law (the IDA-PBC of Ortega, Spong, Gomez-Estern, Blankenstein 2002, as used by Acosta
et al. 2005 for underactuation degree one), with :math:`G = [0;\\ I_m]` (so
:math:`(G^\\top G)^{-1}G^\\top` keeps the actuated rows), :math:`p = M(q)\\dot q` and
:math:`\\tilde p = M_d^{-1}(q) p`:

.. math::

    u = \\underbrace{G^\\top\\big(\\nabla_q H - M_d M^{-1}\\nabla_q H_d + J_2 \\tilde p\\big)}_{
        u_{es}}\\; - \\; K_v G^\\top \\tilde p,

    \\nabla_q H = -\\tfrac12 \\big(\\dot q^\\top \\tfrac{\\partial M}{\\partial q_k}\\dot q\\big)_k
        + \\nabla V,\\qquad
    \\nabla_q H_d = -\\tfrac12\\, m_{d,11}'(q_r)\\, \\tilde p_1^2\\, e_r + \\nabla V_d,

with M_d(q_r), V_d and J_2 of :mod:`pidpbc_pin.ida.matching` (the kinetic ODE solved along
q_r, V_d = V_p(q_r) + 1/2 z^T P z). The first row of the bracket, which G^T drops, is the
left side of the matching equations (KE) + (PE) and vanishes; so the closed loop is the
port-Hamiltonian target of the matching module and, along it,

.. math::

    \\dot H_d = -\\tilde p^\\top G K_v G^\\top \\tilde p \\le 0,\\qquad
    H_d = \\tfrac12 p^\\top M_d^{-1} p + V_d(q),

:meth:`IDAPBC.lyapunov` and :meth:`IDAPBC.dissipation_rate`. (q*, 0) is a strict minimum
of H_d (condition ``V_d minimum``), hence stable; asymptotically stable when
:math:`G^\\top M_d^{-1} p \\equiv 0` only at q* (LaSalle's invariance principle, the
argument of both papers, which this library checks on runs, not in general).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .. import validation
from ..errors import ConfigurationError, IdaPbcError
from ..linearization import Linearization, linearize
from ..protocols import SeedLike
from ..robot import Robot
from .design import Design, check_inertia, design, square

__all__ = ["IDAPBC", "DiscreteIDAPBC"]

_NO_STATE = np.zeros(0)
_NO_STATE.setflags(write=False)

#: Relative step of the central differences of :meth:`IDAPBC.linearize`.
LINEARIZE_STEP = 1e-6


class _Terms(NamedTuple):
    """The design's terms at one configuration (see :meth:`IDAPBC._terms`)."""

    M: np.ndarray  # M(q)
    D: np.ndarray  # dM/dq, D[:, :, k] = dM/dq_k
    gV: np.ndarray  # grad V
    Md: np.ndarray  # M_d(q_r)
    W: np.ndarray  # M^-1 M_d
    dmd: float  # m_d11'(q_r)
    w: np.ndarray  # W e_1
    gVd: np.ndarray  # grad V_d
    Vd: float  # V_d


class IDAPBC:
    """IDA-PBC of a robot with one unactuated coordinate and M depending on one coordinate.

    Args:
        robot: the :class:`~pidpbc_pin.Robot` (nominal model), s = 1.
        q_star: the equilibrium (n,), paper order (:math:`\\partial V/\\partial q_u(q^\\star) = 0`).
        inertia: :math:`M_d(q_r^\\star)` (n, n) symmetric positive definite [kg], [kg m],
            [kg m^2]; its entries but (1,1) stay constant, m_d11 follows the kinetic ODE.
            Default: a :func:`~pidpbc_pin.ida.matching.default_inertia` (first column
            :math:`M(q^\\star) w^\\star` with :math:`|w_r^\\star| = 1`, the sign that gives V_d
            a minimum), its scale κ chosen as below.
        potential_gain: P of :math:`\\Phi(z) = \\tfrac12 z^\\top P z`, scalar, (n-1,) or
            (n-1, n-1), positive definite [J/m^2] or [J/rad^2].
        damping: :math:`K_v`, scalar, (m,) or (m, m), positive definite, [N s/m] or
            [N m s/rad] per unit of :math:`\\tilde p = M_d^{-1}p` [m/s] or [rad/s]. The
            defaults of these three: see below.
        domain: the interval (lower, upper) of q_r [rad] or [m] on which the matching ODEs
            are solved and every condition must hold; default: the largest interval about
            q_r* inside the robot's default range where they hold
            (:func:`~pidpbc_pin.check_idapbc` reports it).
        samples, seed: the seeded samples of the structural checks.

    Attributes:
        robot, q_star: the nominal model and the equilibrium.
        r: index of q_r (the coordinate the matching ODEs run along) in the paper's order.
        inertia, potential_gain, K_v: M_d*, P and the damping of the design.
        interval: the interval (lower, upper) of q_r the ODEs were solved on [rad] or [m].
        table: the :class:`~pidpbc_pin.ida.matching.MatchingTable` of their solution.
        design: the :class:`~pidpbc_pin.ida.design.Design` with every condition checked.

    Raises:
        IdaPbcError: the first condition of :func:`~pidpbc_pin.check_idapbc` that fails
            (``.condition`` names it), and, at run time, a q_r outside ``interval``
            (condition ``"domain"``; the engine stops the run there).
        ConfigurationError: bad shapes or parameters.

    The engine's controller protocol: ``state_size`` 0, ``control`` (tau, empty),
    ``with_setpoint``, ``diagnostics`` (H_d recorded in the trajectory) and
    ``dissipation_rate`` (``simulate(..., solver=Solver(record_dissipation=True))`` integrates
    :math:`\\tilde p_a^\\top K_v \\tilde p_a`, so that :math:`H_d(t) + w(t) = H_d(0)`).

    **Defaults** of ``inertia``, ``potential_gain`` and ``damping`` (each one left ``None``):
    :func:`~pidpbc_pin.ida.matching.default_design`, a deterministic search over a grid of
    designs of the linearised closed loop (in closed form): the fastest decay up to half the
    open loop's rate, then the smallest feedback gain. Untuned beyond that: choose them for
    your robot's torques (:meth:`poles`, :meth:`torque`).

    >>> import numpy as np, pidpbc_pin as pp
    >>> ida = pp.IDAPBC(pp.load_model("cart_pole"), np.zeros(2))
    >>> bool(np.all(ida.poles().real < 0))
    True
    """

    def __init__(
        self,
        robot: Robot,
        q_star: ArrayLike,
        inertia: ArrayLike | None = None,
        potential_gain: ArrayLike | None = None,
        damping: ArrayLike | None = None,
        domain: tuple[float, float] | None = None,
        samples: int = 64,
        seed: SeedLike = 0,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ConfigurationError(
                f"IDAPBC expects a pidpbc_pin.Robot, got {type(robot).__name__}"
            )
        samples, seed = validation.samples(samples), validation.seed(seed)
        q_star = np.array(robot.check_vector(q_star), dtype=float)
        q_star.setflags(write=False)
        n, m = robot.n, robot.m
        Md = None if inertia is None else check_inertia(inertia, n)
        if domain is not None:
            try:
                lo, hi = (float(x) for x in domain)
            except (TypeError, ValueError) as exc:
                raise ConfigurationError(
                    f"domain must be an interval (lower, upper) of q_r, got {domain!r:.60}"
                ) from exc
            if not lo < hi:
                raise ConfigurationError(f"domain must have lower < upper, got {domain!r}")
            domain = (lo, hi)
        P = (
            None
            if potential_gain is None
            else square("potential_gain", potential_gain, n - 1, True)
        )
        Kv = None if damping is None else square("damping", damping, m, True)
        d: Design = design(robot, q_star, Md, domain, samples, seed, P, Kv)
        bad = d.first_failure()
        if bad is not None:
            raise IdaPbcError(bad.name, bad.message)
        assert d.table is not None and d.Md_star is not None and d.interval is not None
        assert d.P is not None and d.K_v is not None
        self.robot = robot
        self.q_star = q_star
        self.design = d
        self.r = d.r
        self.inertia = d.Md_star
        self.table = d.table
        self.interval = d.interval
        self._others = np.array([k for k in range(n) if k != d.r], dtype=int)
        self.potential_gain = np.array(d.P, dtype=float)
        self.K_v = np.array(d.K_v, dtype=float)
        self._params = (inertia, potential_gain, damping, domain, samples, seed)
        for a in (self.inertia, self.potential_gain, self.K_v):
            a.setflags(write=False)

    def __repr__(self) -> str:
        return (
            f"IDAPBC({self.robot.name!r}, q_star={np.array2string(self.q_star, precision=4)}, "
            f"q_r={self.robot.coordinate_names[self.r]!r} in [{self.interval[0]:.4g}, "
            f"{self.interval[1]:.4g}])"
        )

    # ------------------------------------------------------------------ the protocol
    @property
    def state_size(self) -> int:
        """0: a static state feedback."""
        return 0

    def initial_state(self, q0: ArrayLike, v0: ArrayLike) -> np.ndarray:
        """The (empty) controller state."""
        return np.zeros(0)

    #: the status of a run the engine stops at the end of the solved interval
    stop_status = "left_domain"
    #: what :meth:`stop_margin` measures, for the engine's message
    stop_name = "the distance of q_r to the end of the solved interval"
    #: why a run stops there, for the engine's message
    stop_reason = (
        "the matching ODEs are solved on that interval only (IDAPBC(domain=...) sets it; "
        "pp.check_idapbc says how far they can go)"
    )

    def stop_margin(self, q: ArrayLike, v: ArrayLike, xi: ArrayLike) -> float:
        """min(q_r - lower, upper - q_r) [rad] or [m]: positive inside :attr:`interval`; the
        engine stops the run as ``"left_domain"`` where it falls to ``det_threshold`` of its
        initial value (the engine's stop-margin protocol, as PID-PBC's det K(q_u))."""
        s = float(np.asarray(q, dtype=float)[self.r])
        return min(s - self.interval[0], self.interval[1] - s)

    def control(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau (m,) [N] or [N m], empty state rate): the engine's controller protocol."""
        return self.torque(q, v), _NO_STATE

    def with_setpoint(self, q_star: ArrayLike) -> IDAPBC:
        """The same design parameters at another equilibrium (the ODEs solved anew)."""
        return type(self)(self.robot, q_star, *self._params)

    def state_jump(self, new: object, xi: ArrayLike) -> np.ndarray:
        """No controller state to carry across a set-point change."""
        return np.zeros(0)

    # ------------------------------------------------------------------ the design
    def _terms(self, q: np.ndarray) -> _Terms:
        """M, dM/dq, grad V, M_d, m_d11', w, z, grad V_d, V_d at q (checked)."""
        robot, r, n = self.robot, self.r, self.robot.n
        y = self.table(float(q[r]))
        M = robot.mass_matrix(q)
        D = robot.mass_matrix_derivatives(q)
        gV = robot.potential_gradient(q)
        Md = np.array(self.inertia)
        Md[0, 0] = y[0]
        W = np.linalg.solve(M, Md)
        w = W[:, 0]
        dmd = float(w @ D[:, :, 0] @ w) / w[r] if r == 0 else 0.0
        o = self._others
        z = q[o] - self.q_star[o] - y[1:n]
        Pz = self.potential_gain @ z
        gVd = np.zeros(n)
        gVd[o] = Pz
        gVd[r] = float(gV[0]) / w[r] - float((w[o] / w[r]) @ Pz)
        Vd = float(y[n]) + 0.5 * float(z @ Pz)
        return _Terms(M, D, gV, Md, W, dmd, w, gVd, Vd)

    def desired_inertia(self, q: ArrayLike) -> np.ndarray:
        """M_d(q_r) (n, n): m_d11 from the kinetic ODE, the rest of ``inertia``."""
        q = self.robot.check_vector(q)
        Md = np.array(self.inertia)
        Md[0, 0] = self.table(float(q[self.r]))[0]
        return Md

    def desired_potential(self, q: ArrayLike) -> float:
        """V_d(q) = V_p(q_r) + 1/2 z^T P z [J] (0 at q*)."""
        return float(self._terms(self.robot.check_vector(q)).Vd)

    def desired_potential_gradient(self, q: ArrayLike) -> np.ndarray:
        """grad V_d(q) (n,) = V_p'(q_r) e_r + J_z^T P z [N] or [N m]."""
        return np.array(self._terms(self.robot.check_vector(q)).gVd)

    def momentum(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """p = M(q) qdot (n,)."""
        return self.robot.mass_matrix(q) @ self.robot.check_vector(v, "v")

    def interconnection(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """J_2(q, p) (n, n), skew: first row (J_2)_1k = p~^T alpha_k (matching module)."""
        q = self.robot.check_vector(q)
        v = self.robot.check_vector(v, "v")
        t = self._terms(q)
        return self._j2(t, np.linalg.solve(t.Md, t.M @ v))

    def _j2(self, t: _Terms, pt: np.ndarray) -> np.ndarray:
        D, W, w, dmd = t.D, t.W, t.w, t.dmd
        r, n = self.r, self.robot.n
        S = np.zeros((n, n))
        if r == 0:
            S -= W.T @ D[:, :, 0] @ W
        S[0, 0] += w[r] * dmd
        A = -0.5 * S
        A[0, :] = -S[0, :]
        A[:, 0] = 0.0
        j = pt @ A  # j[k] = p~^T alpha_k
        J = np.zeros((n, n))
        J[0, 1:] = j[1:]
        J[1:, 0] = -j[1:]
        return J

    def _law(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bracket of the module docstring (n,) and p~ = M_d^-1 M qdot (n,)."""
        t = self._terms(q)
        M, D, Md = t.M, t.D, t.Md
        p = M @ v
        pt = np.linalg.solve(Md, p)
        gH = -0.5 * (v @ D.reshape(len(v), -1)).reshape(len(v), -1).T @ v + t.gV
        gHd = np.array(t.gVd, dtype=float)
        gHd[self.r] -= 0.5 * t.dmd * pt[0] ** 2
        bracket = gH - t.W.T @ gHd + self._j2(t, pt) @ pt
        return bracket, pt

    def torque(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """u = G^T (grad_q H - M_d M^-1 grad_q H_d + J_2 p~) - K_v G^T p~, (m,) [N] or [N m]."""
        q = self.robot.check_vector(q)
        v = self.robot.check_vector(v, "v")
        bracket, pt = self._law(q, v)
        s = self.robot.s
        return bracket[s:] - self.K_v @ pt[s:]

    def matching_residual(self, q: ArrayLike, v: ArrayLike) -> float:
        """The first row of the bracket (the part G^T drops) [N] or [N m]: (KE) + (PE), 0 to
        rounding where the design holds."""
        q = self.robot.check_vector(q)
        v = self.robot.check_vector(v, "v")
        return float(self._law(q, v)[0][0])

    # ------------------------------------------------------------------ Lyapunov function
    def lyapunov(self, q: ArrayLike, v: ArrayLike) -> float:
        """H_d = 1/2 p^T M_d^-1 p + V_d(q) [J], p = M(q) qdot; 0 at (q*, 0)."""
        q = self.robot.check_vector(q)
        v = self.robot.check_vector(v, "v")
        t = self._terms(q)
        p = t.M @ v
        return 0.5 * float(p @ np.linalg.solve(t.Md, p)) + t.Vd

    def dissipation_rate(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike | None = None, xi_dot: object = None
    ) -> float:
        """p~_a^T K_v p~_a >= 0 [W]: -dH_d/dt along the closed loop on the nominal model."""
        q = self.robot.check_vector(q)
        v = self.robot.check_vector(v, "v")
        t = self._terms(q)
        pa = np.linalg.solve(t.Md, t.M @ v)[self.robot.s :]
        return float(pa @ self.K_v @ pa)

    def lyapunov_rate(self, q: ArrayLike, v: ArrayLike) -> float:
        """dH_d/dt = -p~_a^T K_v p~_a [W] (the design's, :meth:`dissipation_rate`)."""
        return -self.dissipation_rate(q, v)

    def diagnostics(
        self,
        q: np.ndarray,
        v: np.ndarray,
        xi: np.ndarray,
        tau: np.ndarray,
        aux: np.ndarray | None,
        period: float,
    ) -> dict[str, np.ndarray | None]:
        """H_d at the samples (rows), recorded as ``traj.H_d``; nothing else."""
        Hd = np.array([self.lyapunov(qi, vi) for qi, vi in zip(q, v, strict=True)])
        return {"H_d": Hd}

    # ------------------------------------------------------------------ certificate
    def certified_level(self) -> float:
        """c* = min(V_p(lower), V_p(upper)) [J], the ends of the solved interval of q_r.

        Since :math:`H_d \\ge V_d \\ge V_p(q_r)` and V_p increases away from q_r*
        (condition ``V_d minimum``), the set :math:`\\{H_d < c^\\star\\}` with q_r in the
        interval keeps q_r off the interval's ends; H_d does not increase along the closed
        loop, so the set is forward invariant and every run from it stays where the design
        holds (M_d > 0, the matching ODEs solved). Convergence to q* inside it rests on
        LaSalle's argument (the papers' own), which the runs check, not this."""
        n = self.robot.n
        t = self.table
        return float(min(t.values[0, n], t.values[-1, n]))

    def contains(self, q: ArrayLike, v: ArrayLike) -> bool:
        """(q, qdot) in the certified set: q_r in the interval and H_d < :meth:`certified_level`."""
        q = self.robot.check_vector(q)
        lo, hi = self.interval
        if not lo < q[self.r] < hi:
            return False
        return self.lyapunov(q, v) < self.certified_level()

    def characteristic(self, q: ArrayLike) -> np.ndarray:
        """z(q) (n - 1,): q_i - q_i* - Gamma_i(q_r), i != r, the coordinates V_d's free
        function acts on (0 along the curve of V_d's valley through q*)."""
        q = self.robot.check_vector(q)
        y = self.table(float(q[self.r]))
        o = self._others
        return np.asarray(q[o] - self.q_star[o] - y[1 : self.robot.n])

    # ------------------------------------------------------------------ linearisation
    def linearize(self) -> Linearization:
        """The closed loop linearised at (q*, 0): :math:`A + B K`, A, B the plant's
        (:func:`pidpbc_pin.linearization.linearize`) and K = du/dx by central differences of
        :meth:`torque` (step :data:`LINEARIZE_STEP` relative, a documented finite
        difference: the law holds the table's interpolant, whose derivatives are not
        Pinocchio's)."""
        robot, n = self.robot, self.robot.n
        lin = linearize(robot, self.q_star)
        x0 = np.concatenate([self.q_star, np.zeros(n)])
        K = np.empty((robot.m, 2 * n))
        for k in range(2 * n):
            h = LINEARIZE_STEP * max(1.0, abs(x0[k]))
            xp, xm = x0.copy(), x0.copy()
            xp[k] += h
            xm[k] -= h
            K[:, k] = (self.torque(xp[:n], xp[n:]) - self.torque(xm[:n], xm[n:])) / (2 * h)
        return Linearization(
            lin.A + lin.B @ K,
            lin.B,
            lin.state_names,
            lin.input_names,
            lin.q_star,
            lin.tau_star,
            lin.x_star,
            None,
            (),
            f"IDA-PBC closed loop on {robot.name!r}",
        )

    def poles(self) -> np.ndarray:
        """Eigenvalues of the linearised closed loop [1/s], by decreasing real part."""
        w = np.linalg.eigvals(self.linearize().A)
        return w[np.lexsort((w.imag, -w.real))]

    def discrete(self, dt: float) -> DiscreteIDAPBC:
        """A stepper for a real loop with period ``dt`` [s] (:class:`DiscreteIDAPBC`)."""
        return DiscreteIDAPBC(self, dt)


class DiscreteIDAPBC:
    """The static IDA-PBC law for a sampled loop: ``reset(q0)``, then ``tau = step(q, v)``
    once a period ``dt`` [s] (held by the caller's zero-order hold). A static feedback has
    no state to advance: each step evaluates :meth:`IDAPBC.torque` at the measurement."""

    def __init__(self, ctrl: IDAPBC, dt: float) -> None:
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0:
            raise ConfigurationError(f"dt must be a positive period [s], got {dt!r}")
        self.ctrl = ctrl
        self.dt = dt
        self.steps = 0

    def reset(self, q0: ArrayLike, v0: ArrayLike | None = None) -> None:
        """Start a run at q0 (the law is static: only the step count is reset)."""
        self.ctrl.robot.check_vector(q0)
        self.steps = 0

    def step(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """tau (m,) at the measurement (q, v)."""
        self.steps += 1
        return self.ctrl.torque(q, v)
