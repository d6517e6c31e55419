"""The PID-PBC's recorded signals at many samples at once (``PIDPBC.signal_batch``).

The torque of eq. (14) [bark] (or eq. (17) [appdif]), the acceleration of the model, and the
diagnostics of ``PIDPBC.y_d``, ``nonlinear_gain`` (eq. (15) [bark0]), ``lyapunov`` (eq. (33)
[tilhd] with eq. (34) [vdph]), ``storage`` (eq. (28) [u]) and ``input_u`` (eq. (4) [utau]),
evaluated over the N samples of one constant-set-point segment from **one** pass of Pinocchio
calls a sample: ``pin.crba`` and ``pin.computeGeneralizedGravity`` (plus
``pin.computeCoriolisMatrix`` when the torque or the acceleration is asked for, and one or two
``pin.computePotentialEnergy`` when H_d or U is), each function mapped over the samples and
its results joined into one array, feeding one compiled call over the samples
(:func:`pidpbc_pin.law.evaluate_many`, the law's own code). The terms the signals
share are computed once: :math:`M`, :math:`X = m_{aa}^{-1} m_{au}`, :math:`M^{-1} G`,
:math:`y_d`, and the two quadratic forms of the storage functions, from which

.. math::

    H_d = k_e k_u H_u^0 + k_e k_a H_a + \\tfrac12 |y_d|^2_{K_D} + \\tfrac12 |w|^2_{K_I},\\qquad
    U = k_e (k_a H_a + k_u H_u) + \\tfrac12 |y_d|^2_{K_D} + \\tfrac12 |z_1|^2_{K_I},

with :math:`H_u^0 = \\tfrac12 \\dot q_u^\\top m^s_{uu}\\dot q_u + V_u`, :math:`H_a =
\\tfrac12 |X\\dot q_u + \\dot q_a|^2_{m_{aa}}` (eq. (6) [newstofun1]/2) and :math:`w = z_1 -
z_1^\\star` of eq. (24) [z11]: the kinetic energy of eq. (32) [mdph] is :math:`\\tfrac12 \\dot
q^\\top M_d \\dot q = k_e k_u \\tfrac12 \\dot q_u^\\top m^s_{uu}\\dot q_u + k_e k_a H_a +
\\tfrac12 |y_d|^2_{K_D}` for the symmetric :math:`K_D`. Each part is computed only when a
signal that needs it is asked for. V_N(q_u) comes integrated along the motion (the engine's
auxiliary state, :math:`\\dot V_N = m_{aa}^{-1} m_{au} \\dot q_u`, or z1 itself on the
continuous integrator form) instead of a quadrature per sample.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from itertools import repeat
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from . import law
from . import robot as _robot
from ._mapped import calls, crba_calls, stack
from .errors import PidPbcError
from .gains import det_floor
from .robot import _gauss_legendre_coupling, symmetrize_upper

if TYPE_CHECKING:
    from ._pidpbc_like import PidPbcLike
    from .robot import Robot

__all__ = ["SignalBatch", "coupling_potentials", "pidpbc_diagnostics"]

#: The diagnostics a :class:`SignalBatch` gives (those of ``Trajectory``).
NAMES = ("u", "z1", "z2", "y_d", "K", "det_K", "H_d", "U")


def _quad(a: np.ndarray, P: np.ndarray) -> np.ndarray:
    """a_k^T P a_k for each row k."""
    return np.einsum("ni,ij,nj->n", a, P, a)


class SignalBatch:
    """The signals of a PID-PBC at N samples (rows) of one constant-set-point segment.

    Args:
        ctrl: the :class:`~pidpbc_pin.PIDPBC` in force on the segment.
        q, v: states (N, n) [m]/[rad], [m/s]/[rad/s], paper order.
        xi: controller states (N, ``state_size``).
        aux: V_N(q_u) integrated along the motion (N, m), or ``None``.
        period: control period [s] (0: continuous controller).

    Every Pinocchio quantity is computed at most once per sample and only when a signal
    that needs it is asked for; the results are kept for the next request.
    """

    def __init__(
        self,
        ctrl: PidPbcLike,
        q: np.ndarray,
        v: np.ndarray,
        xi: np.ndarray,
        aux: np.ndarray | None = None,
        period: float = 0.0,
    ) -> None:
        self.ctrl = ctrl
        self.q = np.ascontiguousarray(q, dtype=float)
        self.v = np.ascontiguousarray(v, dtype=float)
        self.N = N = len(self.q)
        xi = np.asarray(xi, dtype=float)
        self.xi = xi if xi.ndim == 2 else xi.reshape(N, -1)
        self.aux = aux
        self.period = float(period)
        self._M: np.ndarray | None = None  # crba's upper triangle, Pinocchio's order
        self._g: np.ndarray | None = None  # gravity, Pinocchio's order
        self._C: np.ndarray | None = None  # Coriolis matrix, Pinocchio's order
        self._out: tuple[np.ndarray, ...] | None = None
        self._out_c = False  # _out computed with C (tau and a valid)
        self._out_law = False  # _out computed at the law's z1 (tau valid)

    # ------------------------------------------------------------------ Pinocchio pass
    def _pinocchio_pass(self, with_c: bool) -> None:
        """``pin.crba`` and gravity (and ``pin.computeCoriolisMatrix``) at every sample,
        each once: the calls still missing, each function mapped over the samples
        (:func:`pidpbc_pin._mapped.calls`) and its results joined into one array
        (:func:`pidpbc_pin._mapped.stack`)."""
        need_m, need_c = self._M is None, with_c and self._C is None
        if not (need_m or need_c):
            return
        robot, N, n = self.ctrl.robot, self.N, self.ctrl.robot.n
        model, data = robot.model, robot.data
        inv = robot.tangent_index
        VP = self.v if inv is None else np.ascontiguousarray(self.v[:, inv])
        rows = list(robot.configurations(self.q))  # the row views, made once for every call
        if need_m:
            self._M = stack(crba_calls(model, data, rows), (N, n, n))
            self._g = stack(calls(pin.computeGeneralizedGravity, model, data, rows), (N, n))
        if need_c:
            self._C = stack(calls(pin.computeCoriolisMatrix, model, data, rows, VP), (N, n, n))

    def _grad_v(self) -> np.ndarray:
        """grad V(q) (N, n), paper order (gravity and springs)."""
        if self._out is not None:
            return self._out[6]
        self._pinocchio_pass(False)
        assert self._g is not None
        return self._g[:, self.ctrl.robot.velocity_index] + self.ctrl.robot.spring_force(self.q)

    def _kernel(self, with_c: bool, at_law: bool = False) -> tuple[np.ndarray, ...]:
        """The compiled loop over the samples (:func:`pidpbc_pin.law.evaluate_many`),
        run once; again only when C is first needed, or the torque at the law's z1 of the
        static form (``at_law``), where z1 costs a quadrature a sample."""
        out = self._out
        if out is not None and (self._out_c or not with_c) and (self._out_law or not at_law):
            return out
        self._pinocchio_pass(with_c)
        ctrl = self.ctrl
        robot = ctrl.robot
        self._out_law = at_law or ctrl.form == "integrator"
        Z1 = self.law_z1() if self._out_law else np.zeros((self.N, robot.m))
        N, n, m = self.N, robot.n, robot.m
        out = law.evaluate_outputs(N, n, m)
        C = self._C if with_c else np.zeros((1, n, n))
        spring = robot.spring_force(self.q)  # the springs' k (q - q_0), paper order
        law.load()
        law.evaluate_many(self._M, C, self._g, spring, self.v, Z1, ctrl.law_parameters, with_c, out)
        self._out, self._out_c = out, with_c
        return out

    @functools.cached_property
    def _potential_parts(self) -> tuple[np.ndarray, np.ndarray | None]:
        """V_u(q_u) (N,) and, without cancellation, V_a(q_a) (N,): one
        ``pin.computePotentialEnergy`` each a sample, springs added in batch."""
        return _potentials(self.ctrl.robot, self.q, not self.ctrl.cancel_potential)

    @functools.cached_property
    def _VN(self) -> np.ndarray:
        """V_N(q_u) at the samples (N, m) (:func:`_coupling_potential`)."""
        return _coupling_potential(self.ctrl, self.q, self.xi, self.aux, self.period)

    # ------------------------------------------------------------------ signals
    def law_z1(self) -> np.ndarray:
        """z1 (N, m) as the control law reads it: the integrator of xi, or eq. (24) [z11] at
        q (static form: :meth:`PIDPBC.initial_integrator`, with its quadrature of V_N done for
        all samples at once by :func:`coupling_potentials`)."""
        ctrl, s, m = self.ctrl, self.ctrl.robot.s, self.ctrl.robot.m
        if ctrl.form == "integrator":
            return np.ascontiguousarray(self.xi[:, :m])
        return self._offset(coupling_potentials(ctrl.robot, self.q[:, :s])) + ctrl.z1_equilibrium

    def _offset(self, VN: np.ndarray) -> np.ndarray:
        """z1 - z1* of eq. (24) [z11] at the samples (N, m), from V_N(q_u) (N, m)."""
        ctrl, s, g = self.ctrl, self.ctrl.robot.s, self.ctrl.gains
        return g.ka * (self.q[:, s:] - ctrl.q_star[s:]) + (g.ka - g.ku) * (
            VN - ctrl.coupling_potential_star
        )

    def torque(self) -> np.ndarray:
        """The control law at every sample (N, m) [N] or [N m]: NaN where it is undefined
        (det K below the floor of ``PIDPBC.check_det``, or the law raises)."""
        ctrl, m = self.ctrl, self.ctrl.robot.m
        if not ctrl.plain_evaluate:  # a subclass with its own law
            return _per_sample(ctrl, self.q, self.v, self.xi, m)
        if ctrl.derivative == "filtered":
            self._pinocchio_pass(False)
            tau, yd = np.empty((self.N, m)), np.empty((self.N, m))
            z2 = np.ascontiguousarray(self.xi[:, -m:])
            law.load()
            law.filtered_many(
                self._M,
                self._g,
                ctrl.robot.spring_force(self.q),
                self.v,
                self.law_z1(),
                z2,
                ctrl.law_parameters,
                tau,
                yd,
            )
            return tau
        out = self._kernel(True, at_law=True)
        tau = out[0].copy()
        floor = det_floor(ctrl.gains.ke, m)  # that of PIDPBC.check_det
        tau[~(np.abs(out[1]) > floor)] = np.nan  # also catches NaN
        return tau

    def acceleration(self, force: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
        """qdd (N, n) of the controller's model under the actuated force ``force`` (N, m)
        and the generalised force ``extra`` (N, n) (or none):
        :math:`M^{-1}(G f + f_e - C\\dot q - \\nabla V) = a + Y f + M^{-1} f_e`."""
        out = self._kernel(True)
        qdd = out[5] + np.einsum("nij,nj->ni", out[4], force)
        if extra is not None:
            assert self._M is not None
            M = self.ctrl.robot.permute_matrix(symmetrize_upper(self._M))
            qdd = qdd + np.linalg.solve(M, extra[..., None])[..., 0]
        return qdd

    def values(self, names: Iterable[str], tau: np.ndarray | None) -> dict[str, np.ndarray | None]:
        """The diagnostics ``names`` (a subset of :data:`NAMES`) at the samples; ``tau`` is
        the applied torque (N, m) (needed for ``u`` only)."""
        ctrl, s, m = self.ctrl, self.ctrl.robot.s, self.ctrl.robot.m
        out: dict[str, np.ndarray | None] = {}
        names = set(names)
        if "z2" in names:
            out["z2"] = self.xi[:, -m:].copy() if ctrl.derivative == "filtered" else None
        if "u" in names:
            t = np.asarray(tau, dtype=float).reshape(self.N, m)
            out["u"] = t - self._grad_v()[:, s:] if ctrl.cancel_potential else t.copy()
        w = z1 = None
        if names & {"z1", "H_d", "U"}:
            w = self._offset(self._VN)  # z1 - z1* of eq. (24) [z11]
            z1 = self.xi[:, :m].copy() if ctrl.form == "integrator" else w + ctrl.z1_equilibrium
            out["z1"] = z1
        if not names & {"y_d", "K", "det_K", "H_d", "U"}:
            return {k: out[k] for k in names}
        _, detk, yd, K, _, _, _, quad, _ = self._kernel(False)
        out.update({"y_d": yd.copy(), "K": K.copy(), "det_K": detk.copy()})
        if names & {"H_d", "U"}:
            assert w is not None and z1 is not None
            out.update(self._energies(yd, quad, w, z1))
        return {k: out[k] for k in names}

    def _energies(
        self, yd: np.ndarray, quad: np.ndarray, w: np.ndarray, z1: np.ndarray
    ) -> dict[str, np.ndarray]:
        """H_d and U from the shared terms (module docstring)."""
        ctrl, g = self.ctrl, self.ctrl.gains
        Vu, Va = self._potential_parts
        H_u = quad[:, 0] + Vu
        H_a = quad[:, 1]
        half_yd = 0.5 * _quad(yd, ctrl.KD)
        H_d = g.ke * g.ku * H_u + g.ke * g.ka * H_a + half_yd + 0.5 * _quad(w, ctrl.KI)
        if not ctrl.cancel_potential:
            assert Va is not None
            V0 = self._VN @ ctrl.potential_slope
            H_u = H_u - V0
            H_a = H_a + Va + V0
        U = g.ke * (g.ka * H_a + g.ku * H_u) + half_yd + 0.5 * _quad(z1, ctrl.KI)
        return {"H_d": H_d, "U": U}


def _per_sample(
    ctrl: PidPbcLike, q: np.ndarray, v: np.ndarray, xi: np.ndarray, m: int
) -> np.ndarray:
    """``ctrl.control`` at every sample (N, m), NaN where it raises."""
    tau = np.empty((len(q), m))
    for k in range(len(q)):
        try:
            tau[k] = ctrl.control(q[k], v[k], xi[k])[0]
        except (PidPbcError, np.linalg.LinAlgError):
            tau[k] = np.nan
    return tau


def _potentials(
    robot: Robot, q: np.ndarray, actuated: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """V_u(q_u) = V(q_u, 0) - V(0, 0) (N,) and V_a(q_a) = V(0, q_a) - V(0, 0) (N,) or None."""
    N, n, s = len(q), robot.n, robot.s
    model, data = robot.model, robot.data
    energy = pin.computePotentialEnergy
    V00 = float(energy(model, data, robot.configuration_unchecked(np.zeros(n))))

    def part(keep: slice) -> np.ndarray:
        """V at q with the coordinates outside ``keep`` set to 0, minus V(0, 0)."""
        x = np.zeros_like(q)
        x[:, keep] = q[:, keep]
        X = robot.configurations(x)
        V = np.fromiter(map(energy, repeat(model, N), repeat(data, N), X), float, N) - V00
        if robot.has_springs:
            rest, k = robot.spring_rest, np.zeros(n)
            k[keep] = robot.spring_stiffness[keep]
            d = q - rest
            V = V + 0.5 * np.einsum("ni,i,ni->n", d, k, d) - 0.5 * float(rest @ (k * rest))
        return V

    return part(slice(None, s)), (part(slice(s, None)) if actuated else None)


def _coupling_potential(
    ctrl: PidPbcLike, q: np.ndarray, xi: np.ndarray, aux: np.ndarray | None, period: float
) -> np.ndarray:
    """V_N(q_u) at the samples of one constant-set-point segment (N, m).

    From the auxiliary state when the engine integrated it; on the continuous integrator
    form from z1 itself, which integrates y_d: along the motion
    :math:`z_1(t) - z_1(t_0) = k_a (q_a(t) - q_a(t_0)) + (k_a - k_u)(V_N(t) - V_N(t_0))`,
    with one quadrature at the segment's first sample; else (sampled data, where z1 follows
    Tustin's rule) by quadrature at every sample (:func:`coupling_potentials`).
    """
    robot, g = ctrl.robot, ctrl.gains
    s, m, N = robot.s, robot.m, len(q)
    if aux is not None:
        return np.asarray(aux, dtype=float).reshape(N, m)
    if ctrl.form == "integrator" and period == 0.0 and N:
        VN0 = coupling_potentials(robot, q[:1, :s])[0]
        dz = xi[:, :m] - xi[0, :m] - g.ka * (q[:, s:] - q[0, s:])
        return VN0 + dz / (g.ka - g.ku)
    return coupling_potentials(robot, q[:, :s])


def coupling_potentials(robot: Robot, q_u: np.ndarray) -> np.ndarray:
    """:meth:`Robot.coupling_potential` at N points q_u (N, s) at once: (N, m).

    The same line integral :math:`V_N(q_u) = \\int_0^1 m_{aa}^{-1} m_{au}(t q_u)\\, q_u\\, dt`
    by the same Gauss-Legendre rules and acceptance test
    (:func:`pidpbc_pin.robot._gauss_legendre_coupling`: the ``pin.crba`` calls of every
    node of every point in one loop, the sums vectorised over the points); a point whose two
    rules disagree is passed to :meth:`Robot.coupling_potential` (its adaptive quadrature).
    """
    q_u = np.asarray(q_u, dtype=float)
    rows = np.flatnonzero((q_u != 0.0).any(1))  # V_N(0) = 0 at the others
    out = np.zeros((len(q_u), robot.m))
    if len(rows):
        # read at the call: the tolerances are module settings of pidpbc_pin.robot
        eps = (_robot.COUPLING_EPSABS, _robot.COUPLING_EPSREL)
        fine, ok = _gauss_legendre_coupling(robot, q_u[rows], *eps)
        out[rows[ok]] = fine[ok]
        for r in rows[~ok]:
            out[r] = robot.coupling_potential(q_u[r])
    return out


def pidpbc_diagnostics(
    ctrl: PidPbcLike,
    q: np.ndarray,
    v: np.ndarray,
    xi: np.ndarray,
    tau: np.ndarray,
    aux: np.ndarray | None,
    period: float = 0.0,
) -> dict[str, np.ndarray | None]:
    """z1, z2, u, y_d, K, det_K, H_d, U of the PID-PBC ``ctrl`` at the samples (rows)."""
    return SignalBatch(ctrl, q, v, xi, aux, period).values(NAMES, tau)
