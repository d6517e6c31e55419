"""DOP853, the explicit Runge-Kutta method of order 8(5,3) of Dormand and Prince, owned here.

The engine's continuous runs step with :class:`Dop853`: a self-contained implementation of
the method as E. Hairer and G. Wanner publish it (E. Hairer, S.P. Norsett, G. Wanner,
*Solving Ordinary Differential Equations I. Nonstiff Problems*, 2nd ed., Springer 1993:
Sec. II.4 for the step-size control and the starting step; the method, its 8(5,3) error
estimate and its 7th-order dense output as in Hairer's Fortran code ``dop853.f`` that goes
with the book (version of 25 April 1996, which refers to Sec. II.6 and prints the
coefficients). Its own code uses NumPy and Numba only; nothing of scipy.

**Coefficients.** The nodes, the Butcher matrix, the weights, the two embedded error
estimators and the seven coefficients of the dense output are mathematical constants,
published in the book's code; they are written out below in this module's own layout (the
rational and :math:`\\sqrt 6` nodes as exact expressions, the rest as the published
decimals). A table of numbers is a fact, not an expression under copyright; ``dop853.f``
itself is distributed under Hairer's BSD-style licence, and no line of it or of any other
implementation is reproduced here. ``tests/test_dop853.py`` checks the tableau against the
order conditions (order 8 of the weights, 5 and 3 of the estimators, 7 of the interpolant,
on every rooted tree), so a mistyped digit fails there.

**A step** from :math:`(t, y)` of size :math:`h` makes the twelve stages

.. math::

    k_s = f\\Big(t + c_s h,\\; y + h \\sum_{j<s} a_{sj} k_j\\Big), \\quad s = 1..12,
    \\qquad y_{new} = y + h \\sum_s b_s k_s,

with :math:`k_1 = f(t, y)` the last stage of the previous step (FSAL); the error norm of
DOP853 (the code's ``ERR``) combines the 5th-order estimate
:math:`e_5 = \\sum_s E_{5,s} k_s` and the 3rd-order one
:math:`e_3 = \\sum_s b_s k_s - (\\hat b_1 k_1 + \\hat b_9 k_9 + \\hat b_{12} k_{12})`:

.. math::

    \\mathrm{err} = |h| \\frac{S_5}{\\sqrt{N (S_5 + 0.01 S_3)}}, \\qquad
    S_p = \\sum_i \\Big(\\frac{e_{p,i}}{sc_i}\\Big)^2, \\qquad
    sc_i = \\mathrm{atol}_i + \\mathrm{rtol} \\max(|y_i|, |y_{new,i}|).

The step is accepted when err < 1 and the next size is
:math:`h_{new} = h \\min(10, \\max(0.2, 0.9\\, \\mathrm{err}^{-1/8}))` (HNW I, Sec. II.4,
with safety 0.9 as in ``dop853.f``; the bounds [0.2, 10] are those of scipy's
``solve_ivp``, which the engine used before, where ``dop853.f``'s defaults are [0.333, 6]),
capped at h after a rejection; a rejected step is retried with the factor
:math:`\\max(0.2, 0.9\\, \\mathrm{err}^{-1/8})` (0.2 when err is NaN). The 13th evaluation
:math:`f(t + h, y_{new})` is made only once a step is accepted (as in ``dop853.f``), so a
rejected attempt costs 11 evaluations. A step size below 10 ulps of t fails the run. The
first step is HNW's starting-step algorithm (Sec. II.4) with RMS norms and exponent 1/8.

**Dense output** of order 7 (HNW I, Sec. II.6; ``dop853.f``'s ``CONTD8``): three more stages
:math:`k_{14..16}` at :math:`c = 0.1, 0.2, 7/9` from :math:`k_1..k_{13}` (:math:`k_{13} =
f(t+h, y_{new})`), and with :math:`\\theta = (t - t_{old})/h`, :math:`\\bar\\theta = 1-\\theta`

.. math::

    y(\\theta) = y_{old} + \\theta(F_0 + \\bar\\theta(F_1 + \\theta(F_2 + \\bar\\theta(F_3 +
    \\theta(F_4 + \\bar\\theta(F_5 + \\theta F_6)))))),

:math:`F_0 = y_{new} - y_{old}`, :math:`F_1 = h k_1 - F_0`,
:math:`F_2 = 2F_0 - h(k_1 + k_{13})`, :math:`F_{3+r} = h \\sum_s d_{rs} k_s`.

**Cost.** The vector field is a Python callable (Pinocchio's calls), so the loop over the
stages is Python and each stage's arithmetic one compiled call (the stage state, the
weights, the error norm, the interpolant); sums run in a fixed order with plain IEEE
operations, so a run gives the same bits in every process. Sampling
(:meth:`Dop853.sample_later`) keeps the steps that hold samples and writes their rows at
:meth:`Dop853.flush_samples` (or every :attr:`_Pending.CAPACITY` steps), with the three
extra stages of all the steps held made by one call of ``fun.many(ts, Y)`` a stage where
the field has it (the engine's fused field does).
"""

from __future__ import annotations

import bisect
import math
import warnings
from collections.abc import Callable
from typing import Any, cast

import numpy as np

from ..errors import PidPbcWarning
from ..law import compile_function

__all__ = ["Dop853", "Dop853Interpolant"]


# ------------------------------------------------------------------ the tableau
# Stages 0..11 are the method's twelve, 12 is f(t + h, y_new), 13..15 the dense output's.
_S6 = math.sqrt(6.0)
C = np.array(
    [0.0, 4 * (6 - _S6) / 270, (6 - _S6) / 45, (6 - _S6) / 30, (6 + _S6) / 30, 1 / 3, 1 / 4,
     4 / 13, 127 / 195, 3 / 5, 6 / 7, 1.0, 1.0, 1 / 10, 1 / 5, 7 / 9]
)  # fmt: skip
A = np.zeros((16, 16))
_ROWS = {  # row s: {column j: a_sj} (0-based stages)
    1: {0: 5.26001519587677318785587544488e-2},
    2: {0: 1.97250569845378994544595329183e-2, 1: 5.91751709536136983633785987549e-2},
    3: {0: 2.95875854768068491816892993775e-2, 2: 8.87627564304205475450678981324e-2},
    4: {0: 2.41365134159266685502369798665e-1, 2: -8.84549479328286085344864962717e-1,
        3: 9.24834003261792003115737966543e-1},
    5: {0: 1 / 27, 3: 1.70828608729473871279604482173e-1, 4: 1.25467687566822425016691814123e-1},
    6: {0: 19 / 512, 3: 1.70252211019544039314978060272e-1,
        4: 6.02165389804559606850219397283e-2, 5: -9 / 512},
    7: {0: 3.70920001185047927108779319836e-2, 3: 1.70383925712239993810214054705e-1,
        4: 1.07262030446373284651809199168e-1, 5: -1.53194377486244017527936158236e-2,
        6: 8.27378916381402288758473766002e-3},
    8: {0: 6.24110958716075717114429577812e-1, 3: -3.36089262944694129406857109825e0,
        4: -8.68219346841726006818189891453e-1, 5: 2.75920996994467083049415600797e1,
        6: 2.01540675504778934086186788979e1, 7: -4.34898841810699588477366255144e1},
    9: {0: 4.77662536438264365890433908527e-1, 3: -2.48811461997166764192642586468e0,
        4: -5.90290826836842996371446475743e-1, 5: 2.12300514481811942347288949897e1,
        6: 1.52792336328824235832596922938e1, 7: -3.32882109689848629194453265587e1,
        8: -2.03312017085086261358222928593e-2},
    10: {0: -9.3714243008598732571704021658e-1, 3: 5.18637242884406370830023853209e0,
         4: 1.09143734899672957818500254654e0, 5: -8.14978701074692612513997267357e0,
         6: -1.85200656599969598641566180701e1, 7: 2.27394870993505042818970056734e1,
         8: 2.49360555267965238987089396762e0, 9: -3.0467644718982195003823669022e0},
    11: {0: 2.27331014751653820792359768449e0, 3: -1.05344954667372501984066689879e1,
         4: -2.00087205822486249909675718444e0, 5: -1.79589318631187989172765950534e1,
         6: 2.79488845294199600508499808837e1, 7: -2.85899827713502369474065508674e0,
         8: -8.87285693353062954433549289258e0, 9: 1.23605671757943030647266201528e1,
         10: 6.43392746015763530355970484046e-1},
    13: {0: 5.61675022830479523392909219681e-2, 6: 2.53500210216624811088794765333e-1,
         7: -2.46239037470802489917441475441e-1, 8: -1.24191423263816360469010140626e-1,
         9: 1.5329179827876569731206322685e-1, 10: 8.20105229563468988491666602057e-3,
         11: 7.56789766054569976138603589584e-3, 12: -8.298e-3},
    14: {0: 3.18346481635021405060768473261e-2, 5: 2.83009096723667755288322961402e-2,
         6: 5.35419883074385676223797384372e-2, 7: -5.49237485713909884646569340306e-2,
         10: -1.08347328697249322858509316994e-4, 11: 3.82571090835658412954920192323e-4,
         12: -3.40465008687404560802977114492e-4, 13: 1.41312443674632500278074618366e-1},
    15: {0: -4.28896301583791923408573538692e-1, 5: -4.69762141536116384314449447206e0,
         6: 7.68342119606259904184240953878e0, 7: 4.06898981839711007970213554331e0,
         8: 3.56727187455281109270669543021e-1, 12: -1.39902416515901462129418009734e-3,
         13: 2.9475147891527723389556272149e0, 14: -9.15095847217987001081870187138e0},
}  # fmt: skip
for _s, _row in _ROWS.items():
    for _j, _a in _row.items():
        A[_s, _j] = _a
#: weights b (order 8), 5th-order error weights E5 (stages 0..11)
B = np.zeros(12)
E5 = np.zeros(12)
for _j, _b, _e in (
    (0, 5.42937341165687622380535766363e-2, 0.1312004499419488073250102996e-01),
    (5, 4.45031289275240888144113950566e0, -0.1225156446376204440720569753e01),
    (6, 1.89151789931450038304281599044e0, -0.4957589496572501915214079952e00),
    (7, -5.8012039600105847814672114227e0, 0.1664377182454986536961530415e01),
    (8, 3.1116436695781989440891606237e-1, -0.3503288487499736816886487290e00),
    (9, -1.52160949662516078556178806805e-1, 0.3341791187130174790297318841e00),
    (10, 2.01365400804030348374776537501e-1, 0.8192320648511571246570742613e-01),
    (11, 4.47106157277725905176885569043e-2, -0.2235530786388629525884427845e-01),
):
    B[_j], E5[_j] = _b, _e
A[12, :12] = B  # the 13th stage is the step's end
#: the 3rd-order solution's weights (stages 0, 8, 11): e3 = sum b k - (these) k
BHH = np.array(
    [0.244094488188976377952755905512, 0.733846688281611857341361741547,
     0.0220588235294117647058823529412]
)  # fmt: skip
#: the interpolant's F_3..F_6 = h D @ k (stages 0..15)
D = np.zeros((4, 16))
for _r, _cols in enumerate(
    (
        (-0.84289382761090128651353491142e01, 0.56671495351937776962531783590e00,
         -0.30689499459498916912797304727e01, 0.23846676565120698287728149680e01,
         0.21170345824450282767155149946e01, -0.87139158377797299206789907490e00,
         0.22404374302607882758541771650e01, 0.63157877876946881815570249290e00,
         -0.88990336451333310820698117400e-01, 0.18148505520854727256656404962e02,
         -0.91946323924783554000451984436e01, -0.44360363875948939664310572000e01),
        (0.10427508642579134603413151009e02, 0.24228349177525818288430175319e03,
         0.16520045171727028198505394887e03, -0.37454675472269020279518312152e03,
         -0.22113666853125306036270938578e02, 0.77334326684722638389603898808e01,
         -0.30674084731089398182061213626e02, -0.93321305264302278729567221706e01,
         0.15697238121770843886131091075e02, -0.31139403219565177677282850411e02,
         -0.93529243588444783865713862664e01, 0.35816841486394083752465898540e02),
        (0.19985053242002433820987653617e02, -0.38703730874935176555105901742e03,
         -0.18917813819516756882830838328e03, 0.52780815920542364900561016686e03,
         -0.11573902539959630126141871134e02, 0.68812326946963000169666922661e01,
         -0.10006050966910838403183860980e01, 0.77771377980534432092869265740e00,
         -0.27782057523535084065932004339e01, -0.60196695231264120758267380846e02,
         0.84320405506677161018159903784e02, 0.11992291136182789328035130030e02),
        (-0.25693933462703749003312586129e02, -0.15418974869023643374053993627e03,
         -0.23152937917604549567536039109e03, 0.35763911791061412378285349910e03,
         0.93405324183624310003907691704e02, -0.37458323136451633156875139351e02,
         0.10409964950896230045147246184e03, 0.29840293426660503123344363579e02,
         -0.43533456590011143754432175058e02, 0.96324553959188282948394950600e02,
         -0.39177261675615439165231486172e02, -0.14972683625798562581422125276e03),
    )
):  # fmt: skip
    D[_r, [0, *range(5, 16)]] = _cols

SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
#: the error estimator's order is 7: factors err**(-1/8)
EXPONENT = -1.0 / 8.0
TOO_SMALL_STEP = "Required step size is less than spacing between numbers."
_STAGES = [(s, float(C[s])) for s in range(1, 12)]
_EXTRA = [(s, float(C[s])) for s in range(13, 16)]


# ------------------------------------------------------------------ compiled arithmetic
@compile_function
def _stage(K, s, f, y, h):  # pragma: no cover - compiled
    """K[s-1] <- f; returns y + h sum_{j<s} a_sj K[j] (a new array)."""
    n = y.shape[0]
    out = np.empty(n)
    for i in range(n):
        K[s - 1, i] = f[i]
        acc = 0.0
        for j in range(s):
            a = A[s, j]
            if a != 0.0:
                acc += a * K[j, i]
        out[i] = y[i] + h * acc
    return out


@compile_function
def _finish(K, f, y, h, rtol, atol):  # pragma: no cover - compiled
    """K[11] <- f; (y_new, err): the step's end and DOP853's error norm (module docstring)."""
    n = y.shape[0]
    y_new = np.empty(n)
    s5 = s3 = 0.0
    for i in range(n):
        K[11, i] = f[i]
        acc = 0.0
        e5 = 0.0
        for j in range(12):
            k = K[j, i]
            if B[j] != 0.0:
                acc += B[j] * k
                e5 += E5[j] * k
        e3 = acc - (BHH[0] * K[0, i] + BHH[1] * K[8, i] + BHH[2] * K[11, i])
        y_new[i] = y[i] + h * acc
        sc = atol[i] + rtol * max(abs(y_new[i]), abs(y[i]))
        s5 += (e5 / sc) ** 2
        s3 += (e3 / sc) ** 2
    deno = s5 + 0.01 * s3
    if deno <= 0.0:
        return y_new, 0.0
    return y_new, abs(h) * s5 / math.sqrt(n * deno)


@compile_function
def _coefficients(F, K, h, y_old, y):  # pragma: no cover - compiled
    """The interpolant's F_0..F_6 (rows of F) from the stages K (16 rows) and the ends."""
    for i in range(y.shape[0]):
        dy = y[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (K[12, i] + K[0, i])
        for r in range(4):
            acc = 0.0
            for j in range(16):
                d = D[r, j]
                if d != 0.0:
                    acc += d * K[j, i]
            F[3 + r, i] = h * acc


@compile_function
def _dense_values(F, y_old, t_old, h, ts):  # pragma: no cover - compiled
    """The interpolant at the times ts (the nested form of the docstring), as (len(ts), n)."""
    n = y_old.shape[0]
    out = np.empty((ts.shape[0], n))
    for k in range(ts.shape[0]):
        x = (ts[k] - t_old) / h
        x1 = 1.0 - x
        for i in range(n):
            acc = F[6, i]
            for r in range(5, -1, -1):
                acc = F[r, i] + (x1 if r % 2 == 0 else x) * acc
            out[k, i] = y_old[i] + x * acc
    return out


@compile_function
def _stage_rows(P, S, s):  # pragma: no cover - compiled
    """Stage s's state of every block held (its K in rows 0..15, y_old in row 16, h in
    S[b, 0]): the arithmetic of :func:`_stage`, as (m, n)."""
    out = np.empty((P.shape[0], P.shape[2]))
    for b in range(P.shape[0]):
        out[b] = _stage(P[b], s, P[b, s - 1], P[b, 16], S[b, 0])
    return out


@compile_function
def _fill_steps(P, S, t_out, out):  # pragma: no cover - compiled
    """out[k:k_end] <- the interpolant of block b at t_out[k:k_end], for every block."""
    F = np.empty((7, P.shape[2]))
    for b in range(P.shape[0]):
        h, t_old, k, k_end = S[b, 0], S[b, 1], int(S[b, 2]), int(S[b, 3])
        _coefficients(F, P[b], h, P[b, 16], P[b, 17])
        out[k:k_end] = _dense_values(F, P[b, 16], t_old, h, t_out[k:k_end])


# ------------------------------------------------------------------ the solver
class Dop853Interpolant:
    """The 7th-order interpolant of one step over [t_old, t]: ``sol(t)`` gives the state
    (n,) at a scalar t and the states (n, k) at times (k,)."""

    def __init__(self, t_old: float, t: float, y_old: np.ndarray, F: np.ndarray) -> None:
        self.t_old, self.t, self.h = t_old, t, t - t_old
        self.t_min, self.t_max = min(t_old, t), max(t_old, t)
        self.y_old, self.F = y_old, F

    def __call__(self, t: Any) -> np.ndarray:
        ts = np.asarray(t, dtype=float)
        if ts.ndim > 1:
            raise ValueError("`t` must be a float or a 1-D array.")
        times = np.atleast_1d(ts)
        if self.h == 0:  # a step of length 0: the state itself
            vals = np.repeat(self.y_old[:, None], times.size, axis=1)
        else:
            vals = _dense_values(self.F, self.y_old, self.t_old, self.h, times).T
        return vals[:, 0] if ts.ndim == 0 else vals


class Dop853:
    """DOP853 with step-size control and dense output (see the module docstring).

    ``Dop853(fun, t0, y0, t_bound, *, rtol=1e-3, atol=1e-6, max_step=inf, first_step=None)``
    for a real system y' = fun(t, y); the attributes and calls of a scipy ``OdeSolver``
    that the engine uses: ``t``, ``y``, ``t_old``, ``status`` ("running", "finished",
    "failed"), ``nfev``, ``h_abs`` (the next step size [s]), :meth:`step` (None, or the
    message of a failure) and :meth:`dense_output` (the step's :class:`Dop853Interpolant`).
    """

    def __init__(
        self,
        fun: Callable[[float, np.ndarray], Any],
        t0: float,
        y0: Any,
        t_bound: float,
        max_step: float = math.inf,
        rtol: float = 1e-3,
        atol: Any = 1e-6,
        first_step: float | None = None,
    ) -> None:
        if np.iscomplexobj(y0):
            raise TypeError("DOP853 here integrates real systems; y0 is complex")
        y = np.array(y0, dtype=float).reshape(-1)
        self.n = n = y.size
        self.t, self.t_old, self.t_bound, self.y = float(t0), float(t0), float(t_bound), y
        self.direction = 1.0 if t_bound >= t0 else -1.0
        if not max_step > 0:
            raise ValueError("`max_step` must be positive.")
        self.max_step = float(max_step)
        if rtol < 100 * np.finfo(float).eps:
            warnings.warn(
                f"rtol = {rtol:g} is below 100 eps: raised to it", PidPbcWarning, stacklevel=2
            )
            rtol = 100 * np.finfo(float).eps
        self.rtol = float(rtol)
        self.atol = np.array(np.broadcast_to(np.asarray(atol, dtype=float), (n,)))
        if np.any(self.atol < 0):
            raise ValueError("`atol` must be non-negative.")
        self.status = "running"
        self.nfev, self.njev, self.nlu = 1, 0, 0  # nfev: the f(t0, y0) made here
        self.fun, self.f = fun, fun(self.t, y.copy())
        if not (type(self.f) is np.ndarray and self.f.dtype == y.dtype and self.f.shape == y.shape):
            # a list, or a scalar where n = 1: made an array (raises here where it cannot be)
            self.f = np.array(np.broadcast_to(np.asarray(self.f, dtype=float), y.shape))
            self.fun = lambda t, x: np.array(np.broadcast_to(np.asarray(fun(t, x), float), y.shape))
        self.K = np.zeros((16, n))  # the stages of the last step (rows as in the tableau)
        if first_step is None:
            self.h_abs = self._initial_step()
        else:
            if not first_step > 0:
                raise ValueError("`first_step` must be positive.")
            self.h_abs = min(float(first_step), abs(self.t_bound - self.t))
        self.h_previous = 0.0
        many = getattr(fun, "many", None)
        self._many = many if callable(many) else None
        # the steps held by sample_later: m of them, written at t_out into out
        self._P, self._S = np.zeros((self.CAPACITY, 18, n)), np.zeros((self.CAPACITY, 4))
        self._m = 0
        self._t_out: np.ndarray | None = None
        self._out: np.ndarray | None = None
        self._times: list[float] = []  # t_out as floats

    def _initial_step(self) -> float:
        """HNW I, Sec. II.4: h0 = 0.01 |y0| / |f0| (RMS norms scaled by atol + rtol |y0|),
        one Euler step to estimate f', h1 = (0.01 / max(|f0|, |f'|)) ** (1/8)."""
        t0, y0, f0, n = self.t, self.y, self.f, self.n
        span = abs(self.t_bound - t0)
        if n == 0:
            return math.inf
        if span == 0:
            return 0.0
        scale = self.atol + np.abs(y0) * self.rtol
        d0 = float(np.sqrt(np.mean((y0 / scale) ** 2)))
        d1 = float(np.sqrt(np.mean((f0 / scale) ** 2)))
        h0 = min(1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1, span)
        f1 = self.fun(t0 + self.direction * h0, y0 + self.direction * h0 * f0)
        self.nfev += 1
        d2 = float(np.sqrt(np.mean(((f1 - f0) / scale) ** 2))) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (-EXPONENT)
        return min(100 * h0, h1, span, self.max_step)

    def step(self) -> str | None:
        """One accepted step (retrying rejected sizes); None, or why the run failed."""
        if self.status != "running":
            raise RuntimeError("Attempt to step on a failed or finished solver.")
        if self.n == 0 or self.t == self.t_bound:
            self.t_old = self.t = self.t_bound
            self.status = "finished"
            return None
        t, y, fun, K = self.t, self.y, self.fun, self.K
        d, t_bound = self.direction, self.t_bound
        min_step = 10 * abs(math.nextafter(t, d * math.inf) - t)
        h_abs = max(min(self.h_abs, self.max_step), min_step)
        rejected = False
        while True:
            if h_abs < min_step:
                self.status = "failed"
                return TOO_SMALL_STEP
            t_new = min(t + h_abs, t_bound) if d > 0 else max(t - h_abs, t_bound)
            h = t_new - t
            h_abs = abs(h)
            g = self.f
            for s, c in _STAGES:
                g = fun(t + c * h, _stage(K, s, g, y, h))
            self.nfev += 11
            y_new, err = _finish(K, g, y, h, self.rtol, self.atol)
            if err < 1:
                factor = MAX_FACTOR if err == 0 else min(MAX_FACTOR, SAFETY * err**EXPONENT)
                h_abs *= min(1.0, factor) if rejected else factor
                break
            h_abs *= MIN_FACTOR if err != err else max(MIN_FACTOR, SAFETY * err**EXPONENT)
            rejected = True
        self.f = fun(t_new, y_new)  # f at the end of the step, the next one's first stage
        self.nfev += 1
        self.h_previous, self.t_old, self.t, self.y_old, self.y = h, t, t_new, y, y_new
        self.h_abs = h_abs
        if d * (t_new - t_bound) >= 0:
            self.status = "finished"
        return None

    def _extra_stages(self) -> None:
        """The dense output's stages 13..15 into K (three evaluations), K[12] = f (at the end)."""
        K, h, t_old, y_old, fun = self.K, self.h_previous, self.t_old, self.y_old, self.fun
        g = self.f
        for s, c in _EXTRA:
            g = fun(t_old + c * h, _stage(K, s, g, y_old, h))
        K[15] = g
        self.nfev += 3

    def dense_output(self) -> Dop853Interpolant:
        """The 7th-order interpolant of the last step (three more evaluations)."""
        if self.t == self.t_old:
            return Dop853Interpolant(self.t_old, self.t, self.y.copy(), np.zeros((7, self.n)))
        self._extra_stages()
        F = np.empty((7, self.n))
        _coefficients(F, self.K, self.h_previous, self.y_old, self.y)
        return Dop853Interpolant(self.t_old, self.t, self.y_old, F)

    # -------------------------------------------------------------- sampling in bulk
    #: steps held at most by :meth:`sample_later` (128 blocks of a state of 6 take 110 kB;
    #: a flush's fixed cost is shared by 128 steps)
    CAPACITY = 128

    def sample_later(self, t_out: np.ndarray, k: int, t_hi: float, out: np.ndarray) -> int:
        """Rows ``out[j] = y(t_out[j])`` for j = k, k+1, ... while ``t_out[j] <= t_hi``
        (t_out increasing, inside the last step), written at the next
        :meth:`flush_samples` (or when the buffer is full; a call into other arrays flushes
        first). Returns the j after the last row it will write; ``nfev`` counts the three
        extra evaluations now (made now, or with ``fun.many`` at the flush for every step
        held). ``t_out`` is read once: keep it unchanged while sampling into it.

        A step held is a block of :attr:`_P`, (18, n): its stages (rows 0..15; 13..15 made
        at the flush where the field has ``many``), y_old (16), y (17), and a row of
        :attr:`_S`: (h, t_old, k, j)."""
        if t_out is not self._t_out or out is not self._out:
            self.flush_samples()
            self._t_out, self._out, self._times = t_out, out, t_out.tolist()
        j = bisect.bisect_right(self._times, t_hi, k)
        if j <= k:
            return j
        if self.t == self.t_old:
            out[k:j] = self.y
            return j
        if self._many is None:
            self._extra_stages()
        else:  # rows 13..15 of the block made at the flush
            self.nfev += 3
        P = self._P[self._m]
        P[:16] = self.K
        P[12], P[16], P[17] = self.f, self.y_old, self.y
        self._S[self._m] = (self.h_previous, self.t_old, k, j)
        self._m += 1
        if self._m == self.CAPACITY:
            self.flush_samples()
        return j

    def sample_into(self, t_out: np.ndarray, k: int, t_hi: float, out: np.ndarray) -> int:
        """:meth:`sample_later` with the rows written at once."""
        j = self.sample_later(t_out, k, t_hi, out)
        self.flush_samples()
        return j

    def flush_samples(self) -> None:
        """Write the rows of the steps held by :meth:`sample_later`."""
        m = self._m
        if m == 0:
            return
        P, S = self._P[:m], self._S[:m]
        if self._many is not None:
            self._extra_held(P, S)
        _fill_steps(P, S, self._t_out, self._out)
        self._m = 0

    def _extra_held(self, P: np.ndarray, S: np.ndarray) -> None:
        """The extra stages 13..15 of every block held, a stage at a time: the states by one
        compiled call (the arithmetic of :meth:`_extra_stages`), the field at all of them by
        one call of ``fun.many``."""
        many = cast("Callable[[np.ndarray, np.ndarray], np.ndarray]", self._many)
        for s, c in _EXTRA:
            P[:, s] = many(S[:, 1] + c * S[:, 0], _stage_rows(P, S, s))
