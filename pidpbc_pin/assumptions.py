"""Numerical check of the assumptions of Romero, Donaire, Ortega (2018) on a robot.

:func:`check_assumptions` samples configurations of a box (by default the joint limits,
:meth:`Robot.default_domain`) with a seeded generator and tests, on every sample, the
structural assumptions of the paper that concern the plant:

======  ===================================================================================
A1      input matrix constant, :math:`G = [0_{s\\times m};\\ I_m]`                    (eq. (2) [g])
A2      :math:`M(q) = M(q_u)`
A3      :math:`m_{aa}` constant                                                  (eq. (3) [Mblocks])
A4      :math:`V(q) = V_a(q_a) + V_u(q_u)`, :math:`V_u` bounded below
A6      the rows of :math:`m_{aa}^{-1} m_{au}(q_u)` are gradient fields       (eq. (22) [dotvn])
A8      :math:`V_a(q_a) = s_a^\\top q_a + c_0` (affine)                      (eq. (35) [Vaqa])
A9      :math:`\\operatorname{rank} m_{au}(q_u) = s` and :math:`\\nabla V_u` injective
======  ===================================================================================

A5 and A7 concern the controller gains and are checked by the controller.

Derivatives come from Pinocchio's analytical algorithms through :class:`~pidpbc_pin.Robot`:
:math:`\\partial M/\\partial q_k` from ``computeRNEADerivatives``
(:meth:`Robot.mass_matrix_derivatives`) and the Hessian of V from
``computeGeneralizedGravityDerivatives`` (:meth:`Robot.potential_hessian`). No finite
differences are used.

**Scaled coordinates.** To make every residual dimensionless, and comparable between
revolute and prismatic joints, the checks are done in the scaled coordinates
:math:`\\tilde q_i = q_i / \\ell_i` with :math:`\\ell_i = 1` for a revolute or continuous
joint (an angle in [rad] is already dimensionless) and :math:`\\ell_i = L` [m] for a
prismatic joint, where L is the robot's length scale (:func:`length_scale`). Then

.. math::

    \\tilde M = \\Lambda M \\Lambda, \\qquad
    \\frac{\\partial \\tilde M}{\\partial \\tilde q_k} = \\ell_k\\,\\Lambda
        \\frac{\\partial M}{\\partial q_k}\\Lambda, \\qquad
    \\tilde H = \\Lambda \\nabla^2 V \\Lambda, \\qquad
    \\tilde g = \\Lambda \\nabla V, \\qquad \\Lambda = \\operatorname{diag}(\\ell),

with :math:`\\tilde M` in [kg m^2] and :math:`\\tilde H`, :math:`\\tilde g` in [J] in every
entry. For a robot with only revolute joints the scaling is the identity and a residual is
"per radian". The potential checks divide by :math:`\\|\\tilde H\\|_F + E_0` with the energy
scale :math:`E_0 = m_{tot} |g| L` [J] (total moving mass, gravity, length scale), so that a
robot whose potential has a zero Hessian (no gravity, no springs; or a potential affine in
every coordinate) does not divide by zero.

The verdicts are evidence on the samples, not proofs: an assumption that fails on a sample
fails (up to the tolerance), one that holds on every sample may still fail elsewhere.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import cast

import numpy as np

from . import validation
from .errors import NotInClassError, PidPbcError, URDFError
from .protocols import ArrayLike, DomainLike, FloatArray, IntArray, SeedLike
from .reports import AssumptionResult, CheckReport, _fail, domain_text
from .robot import Robot, require_robot

__all__ = [
    "BISECTION_STEPS",
    "CHUNK_BYTES",
    "IN_CLASS",
    "TOL_EXACT",
    "TOL_RANK",
    "AssumptionReport",
    "AssumptionResult",
    "check_assumptions",
    "domain_text",
    "energy_scale",
    "length_scale",
]

_log = logging.getLogger(__name__)

#: Tolerance of the identities that are exact in floating point when the assumption holds
#: (A2, A3, A4, A6, A8): the relative residuals are then of the order of the machine
#: epsilon (1e-16) times a few, far below this.
TOL_EXACT = 1e-8

#: Lower bound on the A9 margins (smallest singular value of m_au relative to the largest;
#: smallest eigenvalue of the Hessian of V_u, with one sign, relative to its scale).
TOL_RANK = 1e-8

#: The assumptions whose conjunction is ``AssumptionReport.in_class`` (Props 1-3 of the paper).
IN_CLASS = ("A1", "A2", "A3", "A4", "A6")

#: Memory budget [bytes] of the per-sample arrays held at once (about 4 n^2 + m s (s + m)
#: numbers a sample); samples are processed in chunks within it.
CHUNK_BYTES = 32 * 2**20

#: Bisection steps locating a zero of det m_au between two samples of opposite signs (A9):
#: 60 halvings put it within 1e-18 of the segment's length.
BISECTION_STEPS = 60

_DESCRIPTIONS = {
    "A1": "input matrix constant, G = [0; I_m] in q = (q_u, q_a)",
    "A2": "M(q) depends only on q_u",
    "A3": "m_aa constant",
    "A4": "V(q) = V_a(q_a) + V_u(q_u), V_u bounded below",
    "A6": "rows of m_aa^-1 m_au(q_u) are gradient fields",
    "A8": "V_a(q_a) affine",
    "A9": "rank m_au(q_u) = s and grad V_u injective",
}


@dataclass(frozen=True, repr=False)
class AssumptionReport(CheckReport):
    """The results of :func:`check_assumptions` for one robot.

    Attributes:
        results: one :class:`AssumptionResult` per assumption, in the order A1, A2, A3,
            A4, A6, A8, A9.
        samples: number of sampled configurations.
        seed: seed of the generator (``numpy.random.default_rng``).
        domain: sampling box ``(lower, upper)``, arrays of size n [rad] or [m].
        robot_name: name of the robot.
        coordinate_names: joint of each coordinate, order ``q = (q_u, q_a)``.
        s, m: numbers of unactuated and actuated coordinates.
        length_scale: L [m] of the scaled coordinates (see the module docstring).
        energy_scale: :math:`E_0 = m_{tot}|g|L` [J].
        load_notes: what loading the robot changed or reported
            (:attr:`Robot.load_notes <pidpbc_pin.robot.Robot.load_notes>`: an unnamed
            material named, a joint without ``<limit>`` taken as unbounded, a non-physical
            inertia passed with ``inertia_check``...): the verdict is on the robot so read,
            and the report says so.

    Look-up, iteration, rendering and ``to_dict`` come from
    :class:`~pidpbc_pin.reports.CheckReport`.
    """

    _css = "pidpbc-assumptions"
    _what = "assumption"
    _required = IN_CLASS

    s: int
    m: int
    length_scale: float
    energy_scale: float
    load_notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        notes = self.load_notes
        if not isinstance(notes, tuple) or not all(isinstance(n, str) for n in notes):
            raise _fail("AssumptionReport", "load_notes", "a tuple of str", notes)
        for name in ("s", "m"):
            validation.integer(f"AssumptionReport({name}=...)", getattr(self, name))
        for name in ("length_scale", "energy_scale"):
            validation.number(f"AssumptionReport({name}=...)", getattr(self, name), low=0.0)

    @property
    def in_class(self) -> bool:
        """A1, A2, A3, A4 and A6 all hold: the PID-PBC of Props 1-3 applies."""
        return all(self[a].holds for a in IN_CLASS)

    def raise_if_not_in_class(self) -> None:
        """Raise :class:`NotInClassError` for the first of A1-A4, A6 that fails."""
        self.raise_if_failed(IN_CLASS)

    # ------------------------------------------------------------------ hooks
    def _failure(self, r: AssumptionResult) -> PidPbcError:
        return NotInClassError(r.name, r.residual, r.tolerance, r.worst_q, r.message)

    def _title(self) -> str:
        return (
            f"Assumptions of Romero et al. 2018 for robot {self.robot_name!r} "
            f"(n={self.s + self.m}, s={self.s}, m={self.m}); "
            f"q = (q_u, q_a) = ({', '.join(self.coordinate_names)})"
        )

    def _verdict(self) -> tuple[str, bool, str]:
        ok = self.in_class
        fails = ", ".join(a for a in IN_CLASS if not self[a].holds)
        return "in_class", ok, f"In class (A1-A4, A6): {'yes' if ok else f'no (fails {fails})'}."

    def _notes(self) -> list[str]:
        return [
            "Residuals are relative, in scaled coordinates (prismatic lengths / L, "
            f"L = {self.length_scale:.3g} m; energy scale E0 = {self.energy_scale:.3g} J).",
            *(f"Load note: {n}" for n in self.load_notes),
        ]

    def _extra_dict(self) -> dict[str, object]:
        return {
            "s": int(self.s),
            "m": int(self.m),
            "length_scale": float(self.length_scale),
            "energy_scale": float(self.energy_scale),
            "load_notes": list(self.load_notes),
        }


# --------------------------------------------------------------------------- scales
def length_scale(robot: Robot) -> float:
    """Length scale L [m] of a robot: the largest distance along the kinematic tree from
    the first joint to a body's centre of mass.

    .. math::

        L = \\max_j \\Big( \\sum_{i \\in \\mathrm{path}(j)} \\|t_i\\| + \\|c_j\\| \\Big),

    where :math:`t_i` are the translations of the joint placements on the path from the
    root joint to joint j (the root joint's own placement in the world is excluded: it
    does not change the robot's size) and :math:`c_j` is the centre of mass of the bodies
    moved by joint j in its frame. When every term vanishes (point masses at the joint
    origins) L = 1 m.
    """
    model = robot.model
    reach = np.zeros(model.njoints)
    best = 0.0
    for j in range(1, model.njoints):
        parent = model.parents[j]
        step = 0.0 if parent == 0 else float(np.linalg.norm(model.jointPlacements[j].translation))
        reach[j] = reach[parent] + step
        best = max(best, reach[j] + float(np.linalg.norm(model.inertias[j].lever)))
    return best if best > 0.0 else 1.0


def energy_scale(robot: Robot, length: float | None = None) -> float:
    """Energy scale :math:`E_0 = m_{tot} |g| L` [J]: total moving mass [kg] times the
    gravity magnitude [m/s^2] times the length scale L [m] (:func:`length_scale`)."""
    length = length_scale(robot) if length is None else length
    mass = sum(float(robot.model.inertias[j].mass) for j in range(1, robot.model.njoints))
    return mass * float(np.linalg.norm(robot.gravity)) * length


# --------------------------------------------------------------------------- sampling
@dataclass
class _Metrics:
    """Per-sample quantities, each an array over the samples."""

    r2: FloatArray  # A2 residual per sample
    k2: IntArray  # index (in q) of the worst actuated coordinate
    r3: FloatArray
    k3: IntArray
    r4: FloatArray  # cross Hessian residual
    slope: FloatArray  # (N, n): |g~_i(q_u, 0)| / (|g~| + E0), unactuated entries only
    r6: FloatArray
    i6: IntArray  # worst row (actuated index 0..m-1)
    r8: FloatArray
    sv_min: FloatArray  # extreme singular values of m~_au [kg m^2] (NaN when s > m)
    sv_max: FloatArray
    det_sign: FloatArray  # sign of det m~_au when s == m, else 0
    lam_min: FloatArray  # extreme eigenvalues of H~_uu(q_u, 0) [J]
    lam_max: FloatArray


def _fro(x: FloatArray, axes: tuple[int, int]) -> FloatArray:
    return np.sqrt(np.sum(x * x, axis=axes))


def _ratio(num: FloatArray, den: FloatArray) -> FloatArray:
    """num / den with 0 / 0 := 0 (a zero quantity relative to a zero scale)."""
    out = np.zeros(np.broadcast(num, den).shape)
    np.divide(num, den, out=out, where=den > 0.0)
    return out


def _sample(robot: Robot, q: FloatArray, W: FloatArray) -> tuple[FloatArray, ...]:
    """Pinocchio's quantities at one sample q: M, the squared scaled norms of dM/dq_k over
    the actuated k (A2) and of dm_aa/dq_k over every k (A3), the A6 slices dm_au/dq_u and
    dm_aa/dq_u (m s (s + m) numbers), the Hessians of V at q, (q_u, 0) and (0, q_a), grad V
    at (q_u, 0). ``W`` weighs the squared entries of dM/dq_k in |Lambda dM/dq_k Lambda|_F^2.

    Of the (n, n, n) tensor dM/dq only these reductions and copied slices leave the call:
    it is freed before the next sample allocates one (reusing the block avoids fresh page
    faults, which cost as much as the derivatives for n ~ 100)."""
    s, m = robot.s, robot.m
    qu0 = np.concatenate([q[:s], np.zeros(m)])
    D = robot.mass_matrix_derivatives(q)
    Dk, Dr = D[:, :, s:], D[s:, s:, :]
    # einsum with three operands runs in one pass without temporaries and without BLAS.
    return (
        robot.mass_matrix(q),
        np.einsum("ij,ijk,ijk->k", W, Dk, Dk),
        np.einsum("ij,ijk,ijk->k", W[s:, s:], Dr, Dr),
        D[s:, :s, :s].copy(),  # D_au[i, j, k] = dM_{s+i, j}/dq_k, j, k < s
        D[s:, s:, :s].copy(),  # D_aau[i, p, k] = dM_{s+i, s+p}/dq_k, k < s
        robot.potential_hessian(q),
        robot.potential_hessian(qu0)[:s, :s],
        robot.potential_hessian(np.concatenate([np.zeros(s), q[s:]])),
        robot.potential_gradient(qu0),
    )


def _evaluate(robot: Robot, Q: FloatArray, ell: FloatArray, e0: float) -> _Metrics:
    """Evaluate the Pinocchio quantities on a chunk of samples Q (B, n), check them finite
    and reduce them to the per-sample residuals."""
    B, n = Q.shape
    s, m = robot.s, robot.m
    L2 = ell[:, None] * ell[None, :]
    # each quantity stacked over the chunk (the per-sample arrays are freed after this line)
    arrays = [np.array(x) for x in zip(*(_sample(robot, q, L2 * L2) for q in Q), strict=True)]
    M, sq_M, sq_maa, D_au, D_aau, H, Hu0, Ha0, gu0 = arrays
    # NaN and inf in the derivatives propagate to the squared norms.
    finite = np.all([np.isfinite(a.reshape(B, -1)).all(axis=1) for a in arrays], axis=0)
    if not np.all(finite):
        bad = int(np.flatnonzero(~finite)[0])
        raise URDFError(
            "Pinocchio returned non-finite inertia or potential derivatives at q = "
            + np.array2string(Q[bad], precision=4, separator=", ")
            + ": the model's inertial parameters or joint placements are not usable",
            robot.source,
        )
    Ms = M * L2
    Hs = H * L2
    Hu0s = Hu0 * L2[:s, :s]
    Ha0s = Ha0 * L2
    gs = gu0 * ell

    # A2: |dM~/dq~_k|_F / |M~|_F over the actuated k, |dM~/dq~_k| = l_k |Lambda dM/dq_k Lambda|.
    ra = np.sqrt(sq_M) * ell[s:] / _fro(Ms, (1, 2))[:, None]  # (B, m)
    k2 = s + np.argmax(ra, axis=1)
    r2 = np.max(ra, axis=1)
    # A3: |dm~_aa/dq~_k|_F / |m~_aa|_F over every k.
    rk = np.sqrt(sq_maa) * ell / _fro(Ms[:, s:, s:], (1, 2))[:, None]  # (B, n)
    k3 = np.argmax(rk, axis=1)
    r3 = np.max(rk, axis=1)
    # A4 (cross Hessian) and A8 (Hessian of V_a) relative to |H~|_F + E0.
    r4 = _ratio(_fro(Hs[:, :s, s:], (1, 2)), _fro(Hs, (1, 2)) + e0)
    r8 = _ratio(_fro(Ha0s[:, s:, s:], (1, 2)), _fro(Ha0s, (1, 2)) + e0)
    # A4, bounded below: slope of V_u along each unactuated coordinate.
    slope = np.zeros((B, n))
    slope[:, :s] = _ratio(np.abs(gs[:, :s]), (np.linalg.norm(gs[:, :s], axis=1) + e0)[:, None])

    maa = Ms[:, s:, s:]
    mau = Ms[:, s:, :s]
    # A6: J[b, i, j, k] = d Gam~_ij / d q~_uk = m_aa^-1 (dm_au/dq_k - dm_aa/dq_k Gam).
    if s > 1:
        la, lu = ell[s:], ell[:s]
        D_au = D_au * (la[:, None, None] * lu[None, :, None] * lu[None, None, :])
        D_aau = D_aau * (la[:, None, None] * la[None, :, None] * lu[None, None, :])
        try:
            Gam = np.linalg.solve(maa, mau)  # (B, m, s)
        except np.linalg.LinAlgError as exc:
            raise URDFError(
                "the actuated block m_aa of the inertia matrix is singular at a sampled "
                "configuration: the bodies moved by the actuated joints carry no inertia",
                robot.source,
            ) from exc
        T = D_au - np.einsum("bipk,bpj->bijk", D_aau, Gam)
        J = np.linalg.solve(maa, T.reshape(B, m, s * s)).reshape(B, m, s, s)
        asym = _fro(J - np.swapaxes(J, 2, 3), (2, 3))  # (B, m)
        den = _fro(J, (2, 3)) + np.linalg.norm(Gam, axis=2)
        rr = _ratio(asym, den)
        i6 = np.argmax(rr, axis=1)
        r6 = np.max(rr, axis=1)
    else:
        i6, r6 = np.zeros(B, dtype=int), np.zeros(B)
    # A9: rank of m~_au and definiteness of the Hessian of V_u.
    if s <= m:
        sv = cast("FloatArray", np.linalg.svd(mau, compute_uv=False))  # (B, s), descending
        sv_min, sv_max = sv[:, -1], sv[:, 0]
    else:
        sv_min = sv_max = np.full(B, np.nan)
    det_sign = np.linalg.slogdet(mau)[0] if s == m else np.zeros(B)
    lam = cast("FloatArray", np.linalg.eigvalsh(Hu0s))
    return _Metrics(
        r2, k2, r3, k3, r4, slope, r6, i6, r8, sv_min, sv_max, det_sign, lam[:, 0], lam[:, -1]
    )


def _concat(parts: list[_Metrics]) -> _Metrics:
    fields = _Metrics.__dataclass_fields__
    return _Metrics(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields})


# --------------------------------------------------------------------------- checks
def check_assumptions(
    robot: Robot,
    samples: int = 256,
    seed: SeedLike = 0,
    domain: DomainLike = None,
    tolerance: float | None = None,
) -> AssumptionReport:
    """Test assumptions A1-A4, A6, A8 and A9 of Romero et al. 2018 on sampled configurations.

    The configurations are ``samples`` points drawn uniformly from the box ``domain`` by
    ``numpy.random.default_rng(seed)``. All residuals are dimensionless and computed in
    the scaled coordinates of the module docstring (tilde quantities); "max" is over the
    samples q.

    * **A1** (structural): every coordinate is a one-DOF revolute or prismatic joint
      coordinate and each actuator is a force or torque on its own coordinate (the
      :class:`Robot` rejects anything else), so in the order q = (q_u, q_a) the input
      matrix is the constant :math:`G = [0_{s\\times m};\\ I_m]`. Residual 0.
    * **A2**: :math:`r = \\max_q \\max_{k \\in a}
      \\|\\partial\\tilde M/\\partial\\tilde q_k\\|_F / \\|\\tilde M\\|_F`, the relative
      change of M per unit of an actuated scaled coordinate (per radian for a revolute
      joint, per length L for a prismatic one).
    * **A3**: :math:`r = \\max_q \\max_{k} \\|\\partial\\tilde m_{aa}/\\partial\\tilde q_k\\|_F
      / \\|\\tilde m_{aa}\\|_F` over all coordinates k.
    * **A4**: :math:`r = \\max(r_\\times, r_b)` with the cross-Hessian residual
      :math:`r_\\times = \\max_q \\|\\tilde H_{ua}(q)\\|_F / (\\|\\tilde H(q)\\|_F + E_0)`,
      :math:`\\tilde H_{ua} = \\Lambda_u\\,\\partial^2 V/\\partial q_u\\partial q_a\\,\\Lambda_a`
      (zero iff V splits as V_a + V_u), and the bounded-below residual :math:`r_b`.
      :math:`V_u(q_u) = V(q_u, 0)` is bounded below on every coordinate that is revolute
      (gravity is periodic in an angle) or has finite joint limits. An unactuated
      coordinate i that is prismatic, without finite limits and without a spring is a
      straight line along which the subtree translates rigidly, so
      :math:`V_u(q_u + t e_i) = V_u(q_u) + t\\,\\partial_i V_u(q_u)` exactly: V_u is
      unbounded below iff :math:`\\partial_i V_u \\ne 0` somewhere, and
      :math:`r_b = \\max_q |\\tilde g_i(q_u, 0)| / (\\|\\tilde g_u(q_u, 0)\\| + E_0)`. A
      negative spring :math:`k_i < 0` on an unactuated coordinate without finite limits
      makes V_u unbounded below too (:math:`r_b = |k_i|\\ell_i^2 / (|k_i|\\ell_i^2 + E_0)`,
      structural). This is a test for the common ways V_u is unbounded (gravity along a
      free slider), not a proof of boundedness.
    * **A6**: with :math:`\\Gamma = \\tilde m_{aa}^{-1}\\tilde m_{au}` (m x s) and
      :math:`J_i = \\partial \\Gamma_{i\\cdot}/\\partial\\tilde q_u` (s x s), the Jacobian of
      row i, :math:`r = \\max_q \\max_i \\|J_i - J_i^\\top\\|_F / (\\|J_i\\|_F +
      \\|\\Gamma_{i\\cdot}\\|)`, where :math:`\\partial\\Gamma/\\partial q_k =
      m_{aa}^{-1}(\\partial m_{au}/\\partial q_k - \\partial m_{aa}/\\partial q_k\\,\\Gamma)`.
      Under A3 this is the paper's condition on the rows of m_au (m_aa is constant and
      invertible) and it is what makes V_N of eq. (22) [dotvn] exist. For s = 1 a 1 x 1 Jacobian
      is symmetric: A6 holds structurally (residual 0).
    * **A8**: :math:`r = \\max_q \\|\\tilde H_{aa}(0, q_a)\\|_F /
      (\\|\\tilde H(0, q_a)\\|_F + E_0)`: zero iff :math:`V_a(q_a) = V(0, q_a) - V(0, 0)` is
      affine.
    * **A9** (a margin: holds iff :math:`r \\ge` tolerance): :math:`r = \\min(\\rho,
      \\mu)` with the rank margin :math:`\\rho = \\min_q \\sigma_{min}(\\tilde m_{au}(q)) /
      \\max_q \\sigma_{max}(\\tilde m_{au}(q))` over the s singular values
      (:math:`\\rho = 0`, structurally, when s > m: rank m_au <= m < s). When s = m and
      :math:`\\det \\tilde m_{au}` takes both signs on the samples, m_au is singular on the
      segment between two of them (the box is convex, det is continuous): the zero is
      located by bisection and enters :math:`\\rho` (it is then ~0). The injectivity margin
      :math:`\\mu = \\max(\\min_q \\lambda_{min}, \\min_q(-\\lambda_{max})) /
      (\\max_q \\|\\tilde H_{uu}\\|_2 + E_0)` of the eigenvalues of the Hessian of V_u at
      (q_u, 0). :math:`\\mu > 0` means the Hessian is definite with one sign on every
      sample, which on a convex box implies that :math:`\\nabla V_u` is strictly monotone,
      hence injective (a sufficient test).

    Args:
        robot: the robot.
        samples: number of sampled configurations (>= 1).
        seed: seed of ``numpy.random.default_rng``: an int >= 0, a
            ``numpy.random.Generator`` (drawn from once) or a ``numpy.random.SeedSequence``;
            ``None`` draws a fresh seed. The report records the int used
            (:func:`~pidpbc_pin.validation.seed`): passing it back reproduces the report.
        domain: ``None`` for :meth:`Robot.default_domain`; a box ``(lower, upper)`` of two
            arrays of size n in the order ``robot.coordinate_names`` [rad] or [m]; or a
            dict ``{joint: (lower, upper)}`` overriding the default box for some joints.
            ``lower == upper`` fixes a coordinate.
        tolerance: relative tolerance of the identities A2, A3, A4, A6 and A8 (default
            :data:`TOL_EXACT` = 1e-8; A9's margin keeps :data:`TOL_RANK`). The residuals
            are dimensionless: for a model written from parameters they are rounding,
            1e-16 to 1e-13; a CAD export whose centres of mass sit a distance d off their
            axes on links of length l gives residuals of the order of (d / l) times the
            mass ratio involved (a 48 um offset on a 0.3 m inertia-wheel pendulum: 5e-5
            for A8, 3e-4 for A2). A tolerance of 1e-3 accepts such files as "in the class
            up to 0.1 %"; the controller then rests on an approximation of that size.
            A number in (0, 1).

    Returns:
        An :class:`AssumptionReport`; ``report.in_class`` is A1-A4 and A6 all holding.

    Raises:
        ConfigurationError: invalid ``samples`` (at most
            :data:`~pidpbc_pin.validation.MAX_SAMPLES`), ``seed``,
            ``domain`` or ``tolerance``.
        URDFError: Pinocchio's quantities are non-finite or m_aa is singular at a sample.

    Cost per sample: one ``crba``, n ``computeRNEADerivatives`` (the dominant term), three
    ``computeGeneralizedGravityDerivatives`` and one ``computeGeneralizedGravity``; the
    reductions are vectorised over chunks of samples.

    Example:

    >>> import pidpbc_pin as pp
    >>> robot = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    >>> report = pp.check_assumptions(robot, samples=32, seed=0)
    >>> report.in_class, [r.name for r in report.failed()]
    (False, ['A3', 'A4', 'A8', 'A9'])
    >>> report["A2"].holds, report["A2"].residual < 1e-12
    (True, True)
    """
    require_robot(robot, "check_assumptions expects")
    samples = validation.samples(samples)
    seed = validation.seed(seed)
    tol = validation.tolerance(tolerance, "tolerance", TOL_EXACT)
    lo, hi = validation.domain(robot, domain)
    n, s, m = robot.n, robot.s, robot.m
    Q = lo + (hi - lo) * np.random.default_rng(seed).random((samples, n))

    L = length_scale(robot)
    e0 = energy_scale(robot, L)
    ell = np.array([L if k == "prismatic" else 1.0 for k in robot.joint_kinds])  # ell_i
    # 8 bytes a number, twice: the per-sample arrays and their stacks exist at once
    chunk = max(1, CHUNK_BYTES // (16 * (m * s * (s + m) + 4 * n * n + 2 * n)))
    met = _concat([_evaluate(robot, Q[i : i + chunk], ell, e0) for i in range(0, samples, chunk)])

    unused = np.zeros(samples, dtype=int)
    results = [
        _structural("A1", robot, tol),
        _sampled("A2", robot, met.r2, met.k2, Q, L, tol),
        _sampled("A3", robot, met.r3, met.k3, Q, L, tol),
        _a4(robot, met, Q, ell, e0, tol),
        _sampled("A6", robot, met.r6, s + met.i6, Q, L, tol)
        if s > 1
        else _structural("A6", robot, tol),
        # V_a is sampled at (0, q_a)
        _sampled("A8", robot, met.r8, unused, np.where(np.arange(n) < s, 0.0, Q), L, tol),
        _a9(robot, met, Q, ell, e0),
    ]
    report = AssumptionReport(
        results=tuple(results),
        samples=samples,
        seed=seed,
        domain=(lo, hi),
        robot_name=robot.name,
        coordinate_names=tuple(robot.coordinate_names),
        s=s,
        m=m,
        length_scale=L,
        energy_scale=e0,
        load_notes=tuple(robot.load_notes),
    )
    _log.debug(
        "check_assumptions: %r in class: %s (%d samples, seed %d; fails: %s)",
        robot.name,
        report.in_class,
        samples,
        seed,
        ", ".join(r.name for r in results if not r.holds) or "none",
    )
    return report


def _result(
    name: str,
    holds: bool,
    residual: float,
    tol: float,
    worst: ArrayLike | None,
    message: str,
    sense: str = "<=",
    structural: bool = False,
) -> AssumptionResult:
    if worst is not None:
        worst = np.array(worst, dtype=float)
        worst.setflags(write=False)
    # the fields in order; every caller's verdict is a bool, residual and tolerance floats
    return AssumptionResult(
        name, _DESCRIPTIONS[name], holds, residual, tol, worst, message, sense, structural
    )


def _structural(name: str, robot: Robot, tol: float) -> AssumptionResult:
    """An assumption that holds by the robot's structure alone (residual 0)."""
    message = _STRUCTURAL[name].format(n=robot.n, s=robot.s, m=robot.m)
    return _result(name, True, 0.0, tol, None, f"structural: {message}", structural=True)


#: The messages of A1 and of A6 for s = 1, which hold by the robot's structure.
_STRUCTURAL = {
    "A1": "all {n} coordinates are one-DOF joint coordinates and each of the {m} actuators "
    "acts on its own joint, so G = [0_{s}x{m}; I_{m}] in the order (q_u, q_a)",
    "A6": "s = 1, the Jacobian of each row of m_aa^-1 m_au w.r.t. q_u is 1 x 1, hence "
    "symmetric; V_N is the integral of m_aa^-1 m_au(q_u) dq_u",
}


#: The messages of A2, A3, A6 and A8 when they hold and when they fail.
_MESSAGES = {
    "A2": (
        "M does not depend on q_a: max |dM/dq_a|/|M| = {r:.3g} on {N} samples",
        "M depends on actuated {k!r}: |dM/dq_{k}|/|M| = {r:.3g} {unit} at the worst sample",
    ),
    "A3": (
        "m_aa is constant: max |dm_aa/dq|/|m_aa| = {r:.3g} on {N} samples",
        "m_aa varies with {k!r}: |dm_aa/dq_{k}|/|m_aa| = {r:.3g} {unit} at the worst sample",
    ),
    "A6": (
        "Jacobians of the rows of m_aa^-1 m_au w.r.t. q_u are symmetric: max asymmetry "
        "{r:.3g} on {N} samples",
        "row {k!r} of m_aa^-1 m_au is not a gradient field: |J - J^T|/(|J| + |row|) = {r:.3g} "
        "at the worst sample",
    ),
    "A8": (
        "V_a is affine: max |d2V_a/dq_a2|/(|H| + E0) = {r:.3g} on {N} samples",
        "V_a is not affine: |d2V_a/dq_a2|/(|H| + E0) = {r:.3g} at the worst sample",
    ),
}


def _sampled(
    name: str,
    robot: Robot,
    residuals: FloatArray,
    worst_k: IntArray,
    Q: FloatArray,
    L: float,
    tol: float,
) -> AssumptionResult:
    """A2, A3, A6 or A8 from the per-sample residuals at the points Q and the coordinate k
    of each (the worst sample's k and its unit named when the assumption fails)."""
    holds, fails = _MESSAGES[name]
    b = int(np.argmax(residuals))
    r = float(residuals[b])
    ki = int(worst_k[b])
    unit = f"per L = {L:.3g} m" if robot.joint_kinds[ki] == "prismatic" else "per rad"
    k = robot.coordinate_names[ki]
    msg = holds.format(r=r, N=len(Q)) if r <= tol else fails.format(r=r, k=k, unit=unit)
    return _result(name, r <= tol, r, tol, Q[b], msg)


def _a4(
    robot: Robot, met: _Metrics, Q: FloatArray, ell: FloatArray, e0: float, tol: float
) -> AssumptionResult:
    names, s = robot.coordinate_names, robot.s
    b = int(np.argmax(met.r4))
    r_cross = float(met.r4[b])
    k = robot.spring_stiffness
    # unactuated coordinates whose joint has no finite position limits (continuous joints,
    # revolute or prismatic joints without usable URDF limits)
    free = [int(i) for i in np.flatnonzero(~np.isfinite(robot.position_limits()[0][:s]))]
    sliders = [i for i in free if robot.joint_kinds[i] == "prismatic" and k[i] == 0.0]
    r_b, worst_b, why_b, structural_b = 0.0, None, "", False
    if sliders:
        sl = met.slope[:, sliders]
        bb, jj = np.unravel_index(int(np.argmax(sl)), sl.shape)
        r_b = float(sl[bb, jj])
        if r_b > tol:
            i = sliders[int(jj)]
            worst_b = np.concatenate([Q[bb, :s], np.zeros(robot.m)])
            why_b = (
                f"V_u is unbounded below along the unactuated prismatic {names[i]!r} "
                f"(no limits, no spring): dV/dq = {robot.potential_gradient(worst_b)[i]:.3g}"
                f" N along a line where V_u is affine"
            )
    for i in (i for i in free if k[i] < 0.0):
        kk = abs(float(k[i])) * float(ell[i]) ** 2
        if kk / (kk + e0) > r_b:
            r_b, worst_b, structural_b = kk / (kk + e0), None, True
            why_b = (
                f"V_u is unbounded below: negative spring k = {float(k[i]):.3g} on the "
                f"unactuated {names[i]!r}, which has no limits"
            )
    holds = r_cross <= tol and r_b <= tol
    if holds:
        checked = ", ".join(repr(names[i]) for i in sliders) or "none"
        msg = (
            f"max cross Hessian |d2V/dq_u dq_a|/(|H| + E0) = {r_cross:.3g} on {len(Q)} "
            f"samples; V_u bounded below (free unactuated sliders checked: {checked})"
        )
    else:
        cross = (
            f"V does not split as V_a + V_u: |d2V/dq_u dq_a|/(|H| + E0) = {r_cross:.3g} at "
            "the worst sample"
        )
        msg = "; ".join(([cross] if r_cross > tol else []) + ([why_b] if r_b > tol else []))
    if r_b > r_cross:
        return _result("A4", holds, r_b, tol, worst_b, msg, structural=structural_b)
    return _result("A4", holds, r_cross, tol, Q[b], msg)


def _scaled_mau(robot: Robot, q: FloatArray, ell: FloatArray) -> FloatArray:
    s = robot.s
    return robot.mass_blocks(q)[1] * np.outer(ell[s:], ell[:s])


def _locate_rank_drop(robot: Robot, qa: FloatArray, qb: FloatArray, ell: FloatArray) -> FloatArray:
    """Bisect det m~_au along the segment [qa, qb], whose end points have opposite signs
    (:data:`BISECTION_STEPS` halvings, or until det is exactly 0)."""
    sa = np.sign(np.linalg.det(_scaled_mau(robot, qa, ell)))
    ta, tb = 0.0, 1.0
    for _ in range(BISECTION_STEPS):
        tm = 0.5 * (ta + tb)
        sm = np.sign(np.linalg.det(_scaled_mau(robot, qa + tm * (qb - qa), ell)))
        if sm == 0.0:
            return qa + tm * (qb - qa)
        ta, tb = (tm, tb) if sm == sa else (ta, tm)
    return qa + 0.5 * (ta + tb) * (qb - qa)


def _a9(robot: Robot, met: _Metrics, Q: FloatArray, ell: FloatArray, e0: float) -> AssumptionResult:
    s, m = robot.s, robot.m
    # Injectivity margin of grad V_u from the Hessian of V_u at (q_u, 0).
    scale = float(np.max(np.maximum(np.abs(met.lam_min), np.abs(met.lam_max)))) + e0
    pos = float(np.min(met.lam_min))
    neg = float(np.min(-met.lam_max))
    sign, margins = ("positive", met.lam_min) if pos >= neg else ("negative", -met.lam_max)
    mu = float(max(pos, neg) / scale) if scale > 0.0 else 0.0
    worst_mu = np.concatenate([Q[int(np.argmin(margins)), :s], np.zeros(m)])
    inj_ok = mu >= TOL_RANK
    if inj_ok:
        inj_msg = (
            f"Hessian of V_u {sign} definite on all samples (margin {mu:.3g}), so grad "
            "V_u is injective on the box"
        )
    elif max(abs(pos), abs(neg)) == 0.0:
        inj_msg = (
            "the Hessian of V_u is zero on all samples (V_u affine): grad V_u is "
            "constant, not injective"
        )
    else:
        inj_msg = (
            f"Hessian of V_u is not definite with one sign on all samples (eigenvalues "
            f"from {pos:.3g} to {float(np.max(met.lam_max)):.3g} "
            "J): injectivity of grad V_u not established"
        )
    # Rank margin of m_au.
    if s > m:
        rho, worst_rho, rank_ok = 0.0, None, False
        rank_msg = f"structural: rank m_au <= m = {m} < s = {s}"
    else:
        top = float(np.max(met.sv_max))
        b_rho = int(np.argmin(met.sv_min))
        rho = float(met.sv_min[b_rho] / top) if top > 0.0 else 0.0
        worst_rho = Q[b_rho]
        flips = s == m and np.any(met.det_sign > 0) and np.any(met.det_sign < 0)
        if flips and rho >= TOL_RANK:
            # the first sample of each sign
            qa, qb = Q[np.argmax(met.det_sign > 0)], Q[np.argmax(met.det_sign < 0)]
            worst_rho = _locate_rank_drop(robot, qa, qb, ell)
            sv = np.linalg.svd(_scaled_mau(robot, worst_rho, ell), compute_uv=False)
            rho = min(rho, float(sv[-1]) / max(top, float(sv[0])))
            rank_msg = (
                f"m_au is singular inside the box: det m_au changes sign between "
                f"samples, zero located by bisection (sigma_min/sigma_max = {rho:.3g})"
            )
        elif rho >= TOL_RANK:
            rank_msg = f"rank m_au = s = {s}: min sigma_min / max sigma_max = {rho:.3g}"
        else:
            rank_msg = f"m_au loses rank: sigma_min / max sigma_max = {rho:.3g} at a sample"
        rank_ok = rho >= TOL_RANK
    if rank_ok == inj_ok:
        msg = f"{'' if rank_ok else 'both parts fail: '}{rank_msg}; {inj_msg}"
    elif not rank_ok:
        msg = f"rank part fails: {rank_msg} (injectivity: {inj_msg})"
    else:
        msg = f"injectivity part fails: {inj_msg} (rank: {rank_msg})"
    # s > m: decided by the sizes alone (rho = 0), whatever the samples say about V_u
    r, worst = (rho, worst_rho) if rho <= mu or s > m else (mu, worst_mu)
    return _result("A9", rank_ok and inj_ok, r, TOL_RANK, worst, msg, ">=", structural=s > m)
