"""Tangent linearisation of the plant and of the PID-PBC closed loop at an equilibrium.

Everything comes from Pinocchio's analytical derivatives of the articulated-body algorithm
(``pin.computeABADerivatives``) and of the generalised gravity
(``pin.computeGeneralizedGravityDerivatives``); nothing is differentiated numerically.

**Plant.** With x = (q, qdot) in the paper's order q = (q_u, q_a) and the dynamics
:math:`\\ddot q = f(q, \\dot q, \\tau) = M^{-1}(G\\tau - C\\dot q - \\nabla V)` (eq. (1) [lagr]), an
equilibrium (q*, 0) needs :math:`\\nabla V(q^\\star) = G\\tau^\\star`, i.e.
:math:`\\nabla V_u(q^\\star) = 0` (eq. (25) [nabvu1]) and
:math:`\\tau^\\star = \\nabla V_a(q^\\star)`. Then

.. math::

    \\delta\\dot x = \\begin{bmatrix} 0 & I_n \\\\ \\partial_q f & \\partial_{\\dot q} f
    \\end{bmatrix} \\delta x + \\begin{bmatrix} 0 \\\\ M^{-1} G \\end{bmatrix} \\delta\\tau,
    \\qquad \\partial_q f = -M^{-1} \\nabla^2 V(q^\\star) \\text{ at rest}.

Pinocchio's derivatives are taken in the tangent space of its configuration manifold; for the
one-DOF joints of the class (revolute, prismatic, continuous) the tangent coordinate is the
joint angle or displacement itself, so the only change of coordinates is the permutation to
the paper's order (and the joint springs, which Pinocchio does not know, are added here).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._equilibrium import EQUILIBRIUM_TOLERANCE
from ._lazy import LazyModule
from ._pidpbc_like import PidPbcLike
from .errors import ConfigurationError, ControlUnavailable, EquilibriumError
from .robot import Robot, require_robot, symmetrize_upper

if TYPE_CHECKING:
    import control
else:
    control = LazyModule("control", hint="pip install 'pidpbc_pin[control]'")

__all__ = [
    "ControlUnavailable",
    "Linearization",
    "closed_loop_linearization",
    "linearize",
    "plant_derivatives",
]


@dataclass(frozen=True, repr=False)
class Linearization:
    """A linear system :math:`\\delta\\dot x = A\\,\\delta x + B\\,\\delta\\tau` at an equilibrium.

    Attributes:
        A: (N, N) state matrix; N = 2n for the plant, 2n + m (+ m with the filtered derivative)
            for the PID-PBC closed loop.
        B: (N, m) input matrix of the actuated forces [N] or [N m] (for a closed loop: a torque
            disturbance added at the actuators).
        state_names: name of each entry of x: the coordinate names, then ``<name>_dot``, then
            ``z1_<joint>`` and ``z2_<joint>`` for the controller states.
        input_names: the actuated joints, in the order of tau.
        q_star: the equilibrium configuration (n,).
        tau_star: the equilibrium torque grad V_a(q*) (m,).
        x_star: the equilibrium state (N,): (q*, 0, z1*, z2*).
        invariant: ``None``, or (m, N) rows L with L A = 0: the conserved quantity
            :math:`L\\,\\delta x` of a PID with an integrator (kappa of eq. (24) [z11]), whose value
            is fixed by z1(0) (eq. (26) [z10]). :meth:`poles` are taken on its level set.
        invariant_states: indices of the m states (z1) on which L is the identity.
        description: what was linearised.
    """

    A: np.ndarray
    B: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    q_star: np.ndarray
    tau_star: np.ndarray
    x_star: np.ndarray
    invariant: np.ndarray | None = None
    invariant_states: tuple[int, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        for name in ("state_names", "input_names"):
            val = getattr(self, name)
            if not isinstance(val, (tuple, list)) or not all(isinstance(x, str) for x in val):
                raise ConfigurationError(
                    f"Linearization.{name} must be a tuple of str, got {val!r:.60}"
                )
        if not isinstance(self.description, str):
            raise ConfigurationError(
                f"Linearization.description must be a str, got {self.description!r:.60}"
            )
        N, m, idx = len(self.state_names), len(self.input_names), self.invariant_states
        if N < 1 or (self.invariant is None and idx) or not all(0 <= int(i) < N for i in idx):
            raise ConfigurationError(
                f"Linearization needs state names and, for invariant_states, state indices in "
                f"[0, {N}), one per row of invariant; got {N} names and {idx!r:.60}"
            )
        # the expected shape of each array (None: a vector of any size)
        want = {"A": (N, N), "B": (N, m), "q_star": None, "tau_star": None, "x_star": (N,)}
        if self.invariant is not None:
            want["invariant"] = (len(idx), N)
        for name, shape in want.items():
            value = getattr(self, name)
            try:
                arr = np.array(value, dtype=float)
            except (TypeError, ValueError, OverflowError):
                arr = np.full((), np.nan)  # refused below
            fits = arr.ndim == 1 if shape is None else arr.shape == shape
            if not (fits and np.all(np.isfinite(arr))):
                raise ConfigurationError(
                    f"Linearization.{name} must be finite numbers of shape "
                    f"{shape or '(k,)'} ({N} state names, {m} input names), got {value!r:.60}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_states(self) -> int:
        """N, the size of x."""
        return int(self.A.shape[0])

    def __repr__(self) -> str:
        return (
            f"Linearization({self.description or 'linear system'}, states={self.n_states}, "
            f"inputs={self.B.shape[1]}, decay_rate={self.decay_rate():.4g})"
        )

    def reduced(self) -> Linearization:
        """The system on the level set of :attr:`invariant` (itself when there is none).

        With :math:`L = [L_r, I_m]` (identity on the z1 columns), the level set
        :math:`L\\,\\delta x = 0` is parametrised by the other states r as
        :math:`\\delta z_1 = -L_r\\,\\delta r`; since :math:`LA = 0` it is invariant and
        :math:`\\dot r = (A_{rr} - A_{rz} L_r) r`. For the PID-PBC this is the static form of
        the controller (z1 = ``ctrl.initial_integrator(q)``, eq. (24) [z11]), state (q, qdot[, z2]).
        The full A has the eigenvalues of the reduced one plus m at 0.
        """
        if self.invariant is None:
            return self
        z = np.array(self.invariant_states, dtype=int)
        r = np.setdiff1d(np.arange(self.n_states), z)
        Lr = np.linalg.solve(self.invariant[:, z], self.invariant[:, r])
        return replace(
            self,
            A=self.A[np.ix_(r, r)] - self.A[np.ix_(r, z)] @ Lr,
            B=self.B[r],
            state_names=tuple(self.state_names[i] for i in r),
            x_star=self.x_star[r],
            invariant=None,
            invariant_states=(),
            description=f"{self.description}, on the invariant level set (static form)",
        )

    def poles(self) -> np.ndarray:
        """Eigenvalues of A [1/s], on the invariant level set when there is one (N - m of
        them), sorted by decreasing real part."""
        w = np.linalg.eigvals(self.reduced().A)
        return w[np.lexsort((w.imag, -w.real))]

    def decay_rate(self) -> float:
        """:math:`-\\max \\mathrm{Re}` of :meth:`poles` [1/s]: > 0 iff the equilibrium is
        exponentially stable (on the invariant level set)."""
        return float(-np.max(self.poles().real))

    def to_statespace(self) -> control.StateSpace:
        """A ``control.StateSpace`` with C = I (output x) and D = 0, signals named.

        Raises:
            ControlUnavailable: python-control is not installed (``pidpbc_pin[control]``).
        """
        try:
            import control
        except ImportError as exc:
            raise ControlUnavailable(exc) from exc
        N, m = self.B.shape
        return control.ss(
            self.A,
            self.B,
            np.eye(N),
            np.zeros((N, m)),
            states=list(self.state_names),
            inputs=list(self.input_names),
            outputs=list(self.state_names),
        )


def plant_derivatives(
    robot: Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d qdd/dq, d qdd/dqdot, M^-1) of the forward dynamics, (n, n) each, paper order.

    From ``pin.computeABADerivatives`` with the generalised force :math:`G\\tau - k(q - q_0)`
    of the actuators and the joint springs; the springs' :math:`-M^{-1}\\mathrm{diag}(k)` is
    added to d qdd/dq.
    """
    force = np.concatenate([np.zeros(robot.s), tau]) - robot.spring_force(q)  # k = 0: none
    ddq_dq, ddq_dv, Minv = pin.computeABADerivatives(
        robot.model,
        robot.data,
        robot.configuration_unchecked(q),
        robot.to_tangent(v),
        robot.to_tangent(force),
    )
    Minv = robot.permute_matrix(symmetrize_upper(Minv))
    dq, dv = (robot.permute_matrix(np.array(d)) for d in (ddq_dq, ddq_dv))
    return dq - Minv * robot.spring_stiffness[None, :], dv, Minv


def state_names(robot: Robot, controller_states: Sequence[str] = ()) -> tuple[str, ...]:
    """(q names, ``<name>_dot``, then ``<state>_<actuated joint>`` per controller state)."""
    dots = [f"{c}_dot" for c in robot.coordinate_names]
    extra = [f"{z}_{j}" for z in controller_states for j in robot.actuated_joints]
    return (*robot.coordinate_names, *dots, *extra)


def linearize(robot: Robot, q_star: ArrayLike, tau_star: ArrayLike | None = None) -> Linearization:
    """Linearise the plant at the equilibrium (q*, 0) with the torque that holds it there.

    .. math::

        A = \\begin{bmatrix} 0 & I \\\\ \\partial_q f & \\partial_{\\dot q} f \\end{bmatrix},
        \\qquad B = \\begin{bmatrix} 0 \\\\ M^{-1}(q^\\star) G \\end{bmatrix},

    at :math:`(q^\\star, 0, \\tau^\\star)` with :math:`\\tau^\\star = \\nabla V_a(q^\\star)`, from
    ``pin.computeABADerivatives`` (analytical; tangent space = minimal coordinates for
    one-DOF joints). State x = (q, qdot) in the paper's order (q_u, q_a).

    Args:
        robot: the :class:`~pidpbc_pin.Robot`.
        q_star: equilibrium configuration (n,) [rad] or [m], paper order.
        tau_star: optional equilibrium torque (m,) [N] or [N m]; when given it must equal
            grad V_a(q*), the only torque that holds the robot at rest at q*.

    Returns:
        A :class:`Linearization` (A (2n, 2n), B (2n, m), names, q*, tau*).

    Raises:
        ConfigurationError: wrong robot type or shapes.
        EquilibriumError: grad V_u(q_u*) != 0, so no torque holds q* (Prop. 2, eq. (25) [nabvu1]),
            or tau_star differs from grad V_a(q*).

    >>> import numpy as np, pidpbc_pin as pp
    >>> lin = pp.linearize(pp.load_model("cart_pendulum_incline"), np.zeros(2))
    >>> lin.A.shape, lin.B.shape, lin.state_names
    ((4, 4), (4, 1), ('pendulum', 'cart', 'pendulum_dot', 'cart_dot'))
    >>> lin.tau_star.round(3)  # holds the cart on the 20 deg incline [N]
    array([-1.946])
    """
    require_robot(robot)
    s, m = robot.s, robot.m
    q = robot.check_vector(q_star, "q_star").copy()
    grad = robot.potential_gradient(q)
    tol = EQUILIBRIUM_TOLERANCE * robot.gradient_scale()
    res_u = float(np.linalg.norm(grad[:s]))
    if res_u > tol:
        raise EquilibriumError(
            f"q* = {np.array2string(q, precision=6)} is not an equilibrium of {robot.name!r} "
            "for any torque: the unactuated joints "
            f"{', '.join(robot.unactuated_joints)} feel grad V_u(q_u*) = "
            f"{np.array2string(grad[:s], precision=4)} (Prop. 2 needs 0)",
            residual=res_u,
            tolerance=tol,
        )
    tau_eq = grad[s:].copy()
    if tau_star is not None:
        given = robot.check_vector(np.atleast_1d(tau_star), "tau_star", m)
        if np.linalg.norm(given - tau_eq) > tol:
            raise EquilibriumError(
                f"tau_star = {np.array2string(given, precision=6)} does not hold q* at rest: "
                f"the equilibrium torque is grad V_a(q*) = {np.array2string(tau_eq, precision=6)}"
            )
    return _plant_linearization(robot, q, tau_eq)


def _plant_linearization(robot: Robot, q: np.ndarray, tau_eq: np.ndarray) -> Linearization:
    """The plant's A, B at (q, 0, tau_eq), the equilibrium already checked."""
    n, s = robot.n, robot.s
    dq, dv, Minv = plant_derivatives(robot, q, np.zeros(n), tau_eq)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [dq, dv]])
    B = np.vstack([np.zeros((n, robot.m)), Minv[:, s:]])
    return Linearization(
        A,
        B,
        state_names(robot),
        robot.actuated_joints,
        q,
        tau_eq,
        np.concatenate([q, np.zeros(n)]),
        description=f"plant {robot.name!r} at q* = {np.array2string(q, precision=4)}",
    )


def closed_loop_linearization(ctrl: PidPbcLike) -> Linearization:
    """Tangent linearisation of the PID-PBC closed loop at its equilibrium (analytical).

    State x = (q, qdot, z1) with ``derivative="exact"``, (q, qdot, z1, z2) with
    ``"filtered"``; equilibrium x* = (q*, 0, z1*, 0) with z1* = 0 (cancellation of V_a) or
    :math:`-k_e K_I^{-1} s_a` (Prop. 4). The plant part comes from :func:`linearize`:
    :math:`\\delta\\ddot q = A_{qq}\\delta q + A_{qv}\\delta\\dot q + B_a\\delta\\tau` with
    :math:`B_a = M^{-1}G` at :math:`(q^\\star, 0, \\tau^\\star = \\nabla V_a(q^\\star))`.

    **Exact derivative (eq. (14) [bark]).** The law :math:`K u = -K_P y_d - K_I z_1 - S` is, by the
    definition of K and S (eq. (15) [bark0], (16) [bfS]), the implicit equation

    .. math::

        F := k_e u + K_P \\Gamma(q)\\dot q + K_I z_1
             + K_D\\big[\\Gamma(q)\\, f(q, \\dot q, \\tau)
             + \\dot\\Gamma(q, \\dot q)\\dot q\\big] = 0,
        \\qquad \\tau = u + c\\,\\nabla V_a(q),

    with f the nominal forward dynamics, :math:`y_d = \\Gamma(q)\\dot q` (eq. (13) [yd1]) and c = 1
    with cancellation, 0 without. At the equilibrium many terms vanish: :math:`\\dot q = 0`;
    :math:`\\dot\\Gamma\\dot q` is quadratic in :math:`\\dot q` and
    :math:`(\\partial_q\\Gamma)\\dot q = 0`; and :math:`f(q^\\star, 0, \\tau^\\star) = 0`, so
    :math:`(\\partial_q\\Gamma) f` drops out too (in both variants: without cancellation
    :math:`\\tau^\\star = u^\\star = s_a` still holds the robot). What remains is

    .. math::

        \\partial_u F = k_e I + K_D\\Gamma^\\star B_a = K(q_u^\\star), \\quad
        \\partial_q F = K_D\\Gamma^\\star(A_{qq} + c B_a H_a), \\quad
        \\partial_{\\dot q} F = K_P\\Gamma^\\star + K_D\\Gamma^\\star A_{qv}, \\quad
        \\partial_{z_1} F = K_I,

    with :math:`H_a = \\partial_q \\nabla V_a = [\\nabla^2 V]_{a\\cdot}(q^\\star)` (Pinocchio's
    gravity derivatives plus springs), and :math:`\\delta u = -K(q_u^\\star)^{-1}(\\partial_q F
    \\delta q + \\partial_{\\dot q} F\\delta\\dot q + K_I\\delta z_1)`,
    :math:`\\delta\\tau = \\delta u + c H_a \\delta q`. (For a plant without damping
    :math:`A_{qv} = 0` at rest; it is kept as Pinocchio gives it.)

    **Filtered derivative (eq. (17) [appdif]).** :math:`k_e u = -K_P y_d - K_I z_1 - a K_D (y_d -
    z_2)`, :math:`\\dot z_2 = b(y_d - z_2)`: :math:`\\delta u = -[(K_P + a K_D)\\Gamma^\\star
    \\delta\\dot q + K_I \\delta z_1 - a K_D \\delta z_2]/k_e`.

    In both, :math:`\\delta\\dot z_1 = \\Gamma^\\star\\delta\\dot q`, so
    :math:`L = [-\\Gamma^\\star, 0, I_m(, 0)]` satisfies LA = 0: the linearised invariant kappa
    of eq. (24) [z11] (``Linearization.invariant``), which adds m eigenvalues at 0 that z1(0) of
    eq. (26) [z10] removes; ``poles()`` are those on its level set. B is the input of a torque
    disturbance at the actuators (which the controller does not measure).
    """
    robot, g = ctrl.robot, ctrl.gains
    n, s, m = robot.n, robot.s, robot.m
    # q* was checked by the controller (eq. (25) [nabvu1]); tau* = grad V_a(q*) holds it at rest
    q_star = np.array(ctrl.q_star, dtype=float)
    plant = _plant_linearization(robot, q_star, robot.potential_gradient(q_star)[s:])
    Aqq, Aqv, Ba = plant.A[n:, :n], plant.A[n:, n:], plant.B[n:]
    Gam = g.output_matrix(robot.coupling_matrix(q_star))
    Ha = robot.potential_hessian(q_star)[s:, :]
    c = 1.0 if ctrl.cancel_potential else 0.0
    extra = ("z1",) if ctrl.derivative == "exact" else ("z1", "z2")
    N = 2 * n + m * len(extra)
    A = np.zeros((N, N))
    A[: 2 * n, : 2 * n] = plant.A
    if ctrl.derivative == "exact":  # d tau/d(q, qdot, z1) = -K(q_u*)^-1 d F + (c H_a, 0, 0)
        dF = [ctrl.KD @ Gam @ (Aqq + c * Ba @ Ha), ctrl.KP @ Gam + ctrl.KD @ Gam @ Aqv, ctrl.KI]
        dtau = -np.linalg.solve(ctrl.nonlinear_gain(q_star), np.hstack(dF))
        dtau[:, :n] += c * Ha
    else:
        a, b = ctrl.filter_a, ctrl.filter_b
        dtau = np.hstack([c * Ha, -((ctrl.KP + a * ctrl.KD) @ Gam), -ctrl.KI, a * ctrl.KD])
        dtau[:, n:] /= g.ke
        A[2 * n + m :, n : 2 * n] = b * Gam  # dz2/dt = b (y_d - z2)
        A[2 * n + m :, 2 * n + m :] = -b * np.eye(m)
    A[n : 2 * n] += Ba @ dtau
    A[2 * n : 2 * n + m, n : 2 * n] = Gam  # dz1/dt = y_d
    B = np.vstack([np.zeros((n, m)), Ba, np.zeros((N - 2 * n, m))])
    L = np.hstack([-Gam, np.zeros((m, n)), np.eye(m), np.zeros((m, N - 2 * n - m))])
    x_star = np.concatenate([q_star, np.zeros(n), ctrl.z1_equilibrium, np.zeros(N - 2 * n - m)])
    variant = "with" if ctrl.cancel_potential else "without"
    return Linearization(
        A,
        B,
        state_names(robot, extra),
        robot.actuated_joints,
        ctrl.q_star,
        plant.tau_star,
        x_star,
        L,
        tuple(range(2 * n, 2 * n + m)),
        f"PID-PBC closed loop on {robot.name!r} ({ctrl.derivative} derivative, {variant} "
        "cancellation of V_a)",
    )
