"""The gain conditions of the PID-PBC: A5, A7 and the sign condition of Lemma 1 (Sec. 3-4).

* **A5** (well-posedness of eq. (14) [bark]): det K(q_u) of eq. (15) [bark0] keeps one sign
  and stays away from 0 on the domain;
* **A7**: the desired inertia M_d(q_u) of eq. (32) [mdph] is positive definite and the desired
  potential V_d of eq. (34) [vdph] has an isolated minimum at q* (Prop. 3: then H_d of eq.
  (33) [tilhd] is a Lyapunov function);
* **Lemma 1**: sign(k_e) = sign(k_a) = sign(k_u) (eq. (18) [sigcon]);
* **filter** (``derivative="filtered"``): the fast mode of the approximate differentiator of
  eq. (17) [appdif] decays.

:func:`check_gains` checks them on seeded samples of a domain and returns a
:class:`GainReport`; :func:`warn_if_not_stabilising` checks A5, A7 and the linearised poles at
q* alone, on construction. Both read the controller through
:class:`~pidpbc_pin._pidpbc_like.PidPbcLike` (its M_d, V_d, det K and poles), so this module
never imports :mod:`pidpbc_pin.controller`, which imports it (:meth:`PIDPBC.check_gains
<pidpbc_pin.PIDPBC.check_gains>` is a one-line shortcut). A numerical check is evidence on
samples: the report names the domain, the samples and the worst configuration found.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from . import validation
from ._pidpbc_like import GainsLike, PidPbcLike
from .errors import GainError, GainWarning, PidPbcError
from .law import SINGULAR_GAIN_TOLERANCE
from .protocols import DomainLike, FloatArray, SeedLike
from .reports import AssumptionResult, CheckReport
from .robot import SCALE_FLOOR

__all__ = [
    "A5_MARGIN",
    "HESSIAN_RTOL",
    "RHP_POLE_RTOL",
    "VD_RTOL",
    "GainReport",
    "check_gains",
    "det_floor",
    "require_well_posed",
    "warn_if_not_stabilising",
]

#: A5 in :func:`check_gains`: min |det K(q_u)| / |k_e|^m over the samples must exceed
#: this margin.
A5_MARGIN = 1e-6

#: A7 in :func:`check_gains`: the Hessian of V_d at q* counts as positive definite
#: when its smallest eigenvalue exceeds this fraction of its largest.
HESSIAN_RTOL = 1e-12

#: A7 in :func:`check_gains`: a sample with V_d(q) < V_d(q*) - VD_RTOL max(1, |V_d(q*)|)
#: shows the minimum at q* to be only local (rounding is not counted).
VD_RTOL = 1e-12

#: On construction, a pole of the linearised closed loop counts as in the right half plane
#: (a :class:`~pidpbc_pin.GainWarning`) when its real part exceeds this fraction of the
#: largest pole modulus (at least 1 1/s): rounding of a pole on the imaginary axis is not.
RHP_POLE_RTOL = 1e-9


def check_gains(
    ctrl: PidPbcLike, samples: int = 256, domain: DomainLike = None, seed: SeedLike = 0
) -> GainReport:
    """Check A5, A7 and the sign condition of Lemma 1 of a PID-PBC ``ctrl`` on seeded samples
    of a domain (:meth:`PIDPBC.check_gains <pidpbc_pin.PIDPBC.check_gains>` calls it).

    * **A5**: det K(q_u) keeps one sign and stays away from 0: residual
      :math:`\\min |\\det K| / |k_e|^m` must exceed the tolerance and det K must not change
      sign (a sign change means a zero crossing on a connected domain).
    * **A7**: M_d(q_u) > 0 on every sample (residual: smallest eigenvalue over largest) and
      V_d with an isolated minimum at q*: the Hessian at q*,
      :math:`k_e k_u \\nabla^2 V_u(q_u^\\star) \\oplus 0 + J^\\top K_I J` with
      :math:`J = [(k_a-k_u) m_{aa}^{-1} m_{au}(q_u^\\star),\\; k_a I]`, positive definite, and
      V_d(q) > V_d(q*) on every sample.
    * **Lemma 1**: sign(k_e) = sign(k_a) = sign(k_u) (eq. (18) [sigcon]), which gives the
      passivity (L2-stability) argument of Sec. 3.
    * **filter** (``derivative="filtered"`` only): with :math:`e = y_d - z_2`,
      :math:`\\dot e = -(bI + \\tfrac{a}{k_e}(K(q_u) - k_e I))\\, e + \\dots`, a fast mode
      that decays only if :math:`\\min \\mathrm{Re\\,eig}(bI + \\tfrac{a}{k_e}(K - k_e I)) > 0`
      (residual: that minimum over b). For a = b: K/k_e must have eigenvalues with
      positive real parts, which the Sec. 6.2 gains (K < 0 < k_e) violate at every
      bandwidth. A5 is reported but not required.

    ``domain``: as for :func:`~pidpbc_pin.check_assumptions`; ``None`` (and the joints a
    dict does not name) take the default box centred on q*
    (:func:`~pidpbc_pin.validation.centred_domain`: [q*_i - pi, q*_i + pi] for a joint
    without limits, so that a q* just past pi lies inside).

    Returns a :class:`GainReport` (the same form as the checker's report).

    Raises:
        ConfigurationError: invalid ``samples`` (at most
            :data:`~pidpbc_pin.validation.MAX_SAMPLES`), ``domain`` or ``seed``.
    """
    robot = ctrl.robot
    samples = validation.samples(samples)
    seed = validation.seed(seed)
    box = validation.domain(robot, domain, centre=ctrl.q_star)
    qs = np.random.default_rng(seed).uniform(box[0], box[1], size=(samples, robot.n))
    filtered = [_filter(ctrl, qs)] if ctrl.derivative == "filtered" else []
    return GainReport(
        results=(_a5(ctrl, qs), *filtered, _a7(ctrl, qs), _lemma1(ctrl.gains)),
        samples=len(qs),
        seed=seed,
        domain=box,
        robot_name=robot.name,
        coordinate_names=robot.coordinate_names,
        controller=repr(ctrl),
    )


def det_floor(ke: float, m: int) -> float:
    """:math:`|\\det K|` at or under which the exact-derivative law counts as singular (A5
    fails at that state, eq. (15) [bark0]): :data:`~pidpbc_pin.law.SINGULAR_GAIN_TOLERANCE`
    :math:`|k_e|^m`."""
    return SINGULAR_GAIN_TOLERANCE * abs(ke) ** m


def require_well_posed(ctrl: PidPbcLike) -> None:
    """Step 4 of the construction of :class:`~pidpbc_pin.PIDPBC`: K(q_u*) invertible (A5 at
    the equilibrium, |det K| above :data:`~pidpbc_pin.law.SINGULAR_GAIN_TOLERANCE` |k_e|^m)
    for the exact derivative, else a :class:`~pidpbc_pin.GainError`."""
    if ctrl.derivative != "exact":
        return
    detK = ctrl.det_gain(ctrl.q_star)
    if abs(detK) <= det_floor(ctrl.gains.ke, ctrl.robot.m):
        raise GainError(
            f"det K(q_u*) = {detK:.3g}: the gains make the control law singular at the "
            "equilibrium (A5 fails); change ke, ka, ku or KD"
        )


def warn_if_not_stabilising(ctrl: PidPbcLike) -> None:
    """Step 5 of a public construction of :class:`~pidpbc_pin.PIDPBC`: A5 and A7 at q* and
    the poles of the linearised loop (a :class:`~pidpbc_pin.GainWarning` naming what fails,
    pointing at the line that called the constructor).

    At q* only, about 0.4 ms: A5 as in :func:`check_gains` (exact derivative;
    :math:`|\\det K(q_u^\\star)| / |k_e|^m >` :data:`A5_MARGIN`); A7 as there (the
    smallest eigenvalue of :math:`M_d(q^\\star)` over its largest > 0, the Hessian of
    :math:`V_d` at q* positive definite within :data:`HESSIAN_RTOL`); and the rightmost
    of :meth:`~pidpbc_pin.PIDPBC.poles` against :data:`RHP_POLE_RTOL`. Internal
    constructions (the tuner's candidates, :meth:`~pidpbc_pin.PIDPBC.with_setpoint`, i.e. any
    made with the class report passed in) skip it: they neither pay for it nor warn.
    """
    reasons: list[tuple[str, str]] = []
    if ctrl.derivative == "exact":  # _a5's margin at the one sample q*
        margin = abs(ctrl.det_gain(ctrl.q_star)) / abs(ctrl.gains.ke) ** ctrl.robot.m
        if not margin > A5_MARGIN:
            reasons.append(("A5", f"|det K(q_u*)|/|ke|^m = {margin:.3g} <= {A5_MARGIN:g}"))
    w_md, md_ratio = spectrum(ctrl.desired_inertia(ctrl.q_star))
    if not md_ratio > 0:
        reasons.append(("A7", f"M_d(q*) has the eigenvalue {w_md[0]:.4g} <= 0"))
    w_h, h_ratio = spectrum(vd_hessian_of(ctrl))
    if not h_ratio > HESSIAN_RTOL:
        why = f"the Hessian of V_d at q* has the eigenvalue {w_h[0]:.4g}: q* is not an isolated"
        reasons.append(("A7", why + " minimum of V_d"))
    try:  # a 0 joins the poles: it is never in the right half plane
        poles = np.append(ctrl.poles(), 0.0)
    except (PidPbcError, np.linalg.LinAlgError):  # no linearisation: nothing to add
        poles = np.zeros(1, dtype=complex)
    top = complex(poles[int(np.argmax(poles.real))])
    pole = top if top.real > RHP_POLE_RTOL * max(1.0, float(np.abs(poles).max())) else None
    if reasons or pole is not None:
        warnings.warn(
            GainWarning([a for a, _ in reasons], [r for _, r in reasons], pole, repr(ctrl)),
            stacklevel=3,
        )


def _a5(ctrl: PidPbcLike, qs: FloatArray) -> AssumptionResult:
    """A5: det K(q_u) of one sign on the samples and min |det K| / |k_e|^m > A5_MARGIN."""
    dets = np.array([ctrl.det_gain(q) for q in qs])
    margin = float(np.min(np.abs(dets)) / abs(ctrl.gains.ke) ** ctrl.robot.m)
    same_sign = bool(np.all(dets > 0) or np.all(dets < 0))
    msg = (
        f"det K in [{dets.min():.4g}, {dets.max():.4g}] on the samples; min |det K|/|ke|^m"
        f" = {margin:.3g}"
    )
    if not same_sign:
        msg += "; det K changes sign, so it crosses 0 inside the domain"
    holds = ctrl.derivative == "filtered" or (same_sign and margin > A5_MARGIN)
    if ctrl.derivative == "filtered":
        msg += " (not needed by the filtered derivative, which inverts no K; see 'filter')"
    worst = qs[int(np.argmin(np.abs(dets)))]
    return AssumptionResult(
        "A5", "det K(q_u) != 0 (well-posedness)", holds, margin, A5_MARGIN, worst, msg, sense=">="
    )


def _filter(ctrl: PidPbcLike, qs: FloatArray) -> AssumptionResult:
    """The fast mode of the approximate differentiator decays: with e = y_d - z2,
    de/dt = -(b I + (a/k_e)(K(q_u) - k_e I)) e + (slow terms)."""
    g, eye = ctrl.gains, np.eye(ctrl.robot.m)
    a, b = ctrl.filter_a, ctrl.filter_b
    K = np.array([ctrl.nonlinear_gain(q) for q in qs])
    lam = np.linalg.eigvals(b * eye + (a / g.ke) * (K - g.ke * eye)).real.min(axis=1)
    margin = float(lam.min() / b)
    return AssumptionResult(
        "filter",
        "fast mode of the filtered derivative (eq. (17) [appdif]) decays",
        bool(margin > 0),
        margin,
        0.0,
        qs[int(np.argmin(lam))],
        f"min Re eig(b I + (a/ke)(K - ke I))/b = {margin:.3g} with (a, b) = "
        f"({a:g}, {b:g}); for a = b this asks K(q_u)/ke to have eigenvalues with "
        "positive real parts",
        sense=">=",
    )


def spectrum(mat: FloatArray) -> tuple[FloatArray, float]:
    """Eigenvalues of a symmetric matrix, ascending, and the smallest over the largest modulus
    (at least :data:`~pidpbc_pin.robot.SCALE_FLOOR`)."""
    w = np.linalg.eigvalsh(mat).astype(float)
    return w, float(w[0] / max(abs(w[-1]), SCALE_FLOOR))


def vd_hessian(g: GainsLike, KI: FloatArray, X: FloatArray, Hu: FloatArray) -> FloatArray:
    """Hessian of V_d (eq. (34) [vdph]) at q*: :math:`k_e k_u \\nabla^2 V_u(q_u^\\star) \\oplus 0
    + J^\\top K_I J` with :math:`J = \\Gamma(q_u^\\star)` of ``g.output_matrix(X)``, from
    X = m_aa^-1 m_au(q_u*) (m, s) and Hu = Hess V_u(q_u*) (s, s)."""
    s = Hu.shape[0]
    J = g.output_matrix(X)
    H = J.T @ KI @ J
    H[:s, :s] += g.ke * g.ku * Hu
    return H


def vd_hessian_of(ctrl: PidPbcLike) -> FloatArray:
    """:func:`vd_hessian` of a controller at its q*."""
    robot, q, s = ctrl.robot, ctrl.q_star, ctrl.robot.s
    Hu = robot.potential_hessian(q)[:s, :s]
    return vd_hessian(ctrl.gains, ctrl.KI, robot.coupling_matrix(q), Hu)


def _a7(ctrl: PidPbcLike, qs: FloatArray) -> AssumptionResult:
    """A7: M_d(q_u) > 0 on the samples and V_d with an isolated minimum at q* (Hessian
    positive definite); V_d(q) < V_d(q*) on a sample makes the minimum only local."""
    ratios_a = np.array([spectrum(ctrl.desired_inertia(q))[1] for q in qs])
    md_ok = bool(ratios_a.min() > 0)
    wH, hess_ratio = spectrum(vd_hessian_of(ctrl))
    hess_ok = bool(hess_ratio > HESSIAN_RTOL)
    Vd_star = ctrl.desired_potential(ctrl.q_star)
    Vd = np.array([ctrl.desired_potential(q) for q in qs])
    below = Vd < Vd_star - VD_RTOL * max(1.0, abs(Vd_star))
    msg = (
        f"min eig(M_d)/max eig(M_d) = {ratios_a.min():.3g} over the samples; "
        f"Hessian of V_d at q* has eigenvalues in [{wH[0]:.4g}, {wH[-1]:.4g}]"
    )
    if not np.any(below):
        msg += "; V_d(q) > V_d(q*) on every sample"
    else:
        msg += f"; V_d(q) < V_d(q*) on {int(below.sum())} samples (minimum only local)"
    worst = qs[int(np.argmin(ratios_a))] if not md_ok else (None if hess_ok else ctrl.q_star.copy())
    return AssumptionResult(
        "A7",
        "M_d(q_u) > 0 and V_d with an isolated minimum at q*",
        md_ok and hess_ok,
        float(min(ratios_a.min(), hess_ratio)),
        0.0,
        worst,
        msg,
        sense=">=",
    )


def _lemma1(g: GainsLike) -> AssumptionResult:
    """Lemma 1: sign(k_e) = sign(k_a) = sign(k_u) (eq. (18) [sigcon]), structural."""
    same = len({np.sign(g.ke), np.sign(g.ka), np.sign(g.ku)}) == 1
    return AssumptionResult(
        "Lemma1",
        "sign(ke) = sign(ka) = sign(ku) (eq. (18) [sigcon], passivity of the loop)",
        same,
        0.0 if same else 1.0,
        0.0,
        None,
        f"ke = {g.ke:g}, ka = {g.ka:g}, ku = {g.ku:g}",
        structural=True,
    )


@dataclass(frozen=True, repr=False)
class GainReport(CheckReport):
    """Result of :func:`check_gains` (:meth:`PIDPBC.check_gains
    <pidpbc_pin.PIDPBC.check_gains>`): A5, A7 and the sign condition of Lemma 1.

    Attributes:
        results: :class:`~pidpbc_pin.assumptions.AssumptionResult` for "A5", ["filter",]
            "A7", "Lemma1".
        samples, seed, domain: the seeded samples of the box (lower, upper) they rest on.
        robot_name, coordinate_names: the robot and its coordinate order.
        controller: description of the controller checked.

    Look-up, iteration, rendering and ``to_dict`` come from
    :class:`~pidpbc_pin.reports.CheckReport`.
    """

    _css = "pidpbc-gains"
    _required = ("A5", "A7")

    controller: str

    @property
    def lyapunov_stable(self) -> bool:
        """A5 and A7 hold on the samples: Prop. 3 gives a stable equilibrium."""
        return bool(self["A5"].holds and self["A7"].holds)

    def raise_if_not_stable(self) -> None:
        """Raise :class:`~pidpbc_pin.GainError` for the first of A5, A7 that fails."""
        self.raise_if_failed(("A5", "A7"))

    # ------------------------------------------------------------------ hooks
    def _failure(self, r: AssumptionResult) -> PidPbcError:
        return GainError(f"gain condition {r.name} fails: {r.message}")

    def _title(self) -> str:
        return f"Gain conditions of Romero et al. 2018 for {self.controller}"

    def _verdict(self) -> tuple[str, bool, str]:
        ok = self.lyapunov_stable
        return (
            "lyapunov_stable",
            ok,
            f"A5 and A7 (Prop. 3, Lyapunov stability): {'yes' if ok else 'no'}.",
        )

    def _extra_dict(self) -> dict[str, object]:
        return {"controller": self.controller}
