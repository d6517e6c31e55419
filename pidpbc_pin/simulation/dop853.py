"""A lean ``scipy.integrate.DOP853``: scipy's method, steps and numbers, less overhead a stage.

:class:`LeanDOP853` subclasses :class:`scipy.integrate.DOP853` and takes every number of the
method from it: the Butcher tableau (``A``, ``B``, ``C``), the embedded error estimators
(``E5``, ``E3``), the three extra stages of the dense output (``A_EXTRA``, ``C_EXTRA``) and the
interpolant's coefficients (``D``); the step-size rule is scipy's (safety 0.9, factors in
[0.2, 10], exponent -1/8). What it trims is the NumPy work around the vector field, which at
the sizes of a robot (a state of a few to a few tens of entries) costs several times the
arithmetic. Each Runge-Kutta stage

.. math::

    Y_s = y + h \\sum_{j<s} a_{sj} k_j, \\qquad k_s = f(t + c_s h, Y_s),

is scipy's own product ``np.dot(K[:s].T, a[:s])`` (called as ``ndarray.dot``, the same
routine) on operands made once, then one compiled call for the scaling and the sum; the
error norm of DOP853 (Hairer, Norsett, Wanner, *Solving ODEs I*, Ch. II; scipy's form),

.. math::

    \\mathrm{err} = |h| \\frac{\\|e_5\\|^2}{\\sqrt{N (\\|e_5\\|^2 + 0.01 \\|e_3\\|^2)}},
    \\qquad e_p = \\frac{\\sum_j E_{p,j} k_j}{\\mathrm{atol}
    + \\mathrm{rtol}\\max(|y|, |y_{new}|)},

is the two products ``np.dot(K.T, E5)``, ``np.dot(K.T, E3)``, one compiled call for the scale
and the divisions, and the two dot products of ``np.linalg.norm``; the coefficients
:math:`F` of the 7th-order interpolant (after the same three extra evaluations of the
vector field) are ``np.dot(D, K)`` and one compiled call, and the interpolant

.. math::

    y(t_{old} + \\theta h) = y_{old} + \\theta (F_0 + (1-\\theta)(F_1 + \\theta (F_2
    + (1-\\theta)(F_3 + \\dots)))), \\qquad \\theta = (t - t_{old}) / h,

is evaluated at all the times of a step in one compiled call. Sampling a run
(:meth:`LeanDOP853.sample_later`) keeps the step that holds samples (K, y_old, y, h); the
arithmetic of the steps kept, ``np.dot(D, K)`` for each and one compiled call for their
coefficients and values, runs when the caller flushes (:meth:`LeanDOP853.flush_samples`)
or 128 steps are kept: the same numbers, without a matrix product and a compiled call
between every two steps, which also slowed the steps that followed them (measured on the
Sec. 6.2 run, 1001 samples: the steps took 0.6-0.9 ms more than with 2 samples when each
step with samples made its own). The three extra evaluations are made in the step, or,
where the vector field has ``fun.many(ts, Y)`` (the same field at the rows of Y, as the
engine's fused field has), at the flush for every step kept: stage by stage, scipy's
product of each step by one stacked ``np.matmul`` (the same BLAS call a block),
``y_old + dy h`` in one compiled call and one call of ``fun.many`` for all the steps
(Sec. 6.2, 1001 samples: 3.7 against 6.2 us an extra evaluation).

Why the sums stay in NumPy's products: the error estimate is a difference of nearly equal
stage sums (at rtol = 1e-9 its terms are about 1e9 times the result), so a sum taken in
another order than BLAS's changes it by about 1e-7 relative, and with it every later step
size and state. The element-wise work is compiled with the same operations in the same
order (IEEE arithmetic, no fused multiply-add), so steps, ``nfev``, states and dense output
are scipy's bit for bit. Only real (float64), non-vectorised problems take this path;
anything else runs scipy's own code.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from scipy.integrate import DOP853
from scipy.integrate._ivp.dop853_coefficients import N_STAGES
from scipy.integrate._ivp.rk import MAX_FACTOR, MIN_FACTOR, SAFETY, Dop853DenseOutput

from .._kernels_numba import _inline, _njit

__all__ = ["LeanDOP853", "LeanDop853DenseOutput"]


@_njit
def _add_scaled(dy, h, y):  # pragma: no cover - compiled
    """dy <- dy h + y in place (scipy's ``y + dy * h``, the same two roundings)."""
    for i in range(y.shape[0]):
        dy[i] = dy[i] * h + y[i]


@_njit
def _add_scaled_rows(dy, h, y):  # pragma: no cover - compiled
    """dy[j] <- dy[j] h[j] + y[j] in place for each row j (:func:`_add_scaled` a row)."""
    for j in range(y.shape[0]):
        hj = h[j]
        for i in range(y.shape[1]):
            dy[j, i] = dy[j, i] * hj + y[j, i]


@_njit
def _scaled_errors(e5, e3, y, y_new, rtol, atol):  # pragma: no cover - compiled
    """e5 and e3 divided in place by the step's scale atol + rtol max(|y|, |y_new|)."""
    for i in range(y.shape[0]):
        ay = abs(y[i])
        an = abs(y_new[i])
        big = ay if ay > an else an
        if ay != ay:  # NaN propagates, as np.maximum does
            big = ay
        scale = atol[i] + big * rtol
        e5[i] /= scale
        e3[i] /= scale


@_inline
def _coefficients(F, DK, K, h, y_old, y):  # pragma: no cover - compiled
    """The interpolant's coefficients F (rows: powers) in place, from DK = D @ K (4, n), the
    step's stages K (f_old = K[0], f = K[N_STAGES]) and its ends: scipy's arithmetic."""
    for i in range(y.shape[0]):
        dy = y[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2 * dy - h * (K[N_STAGES, i] + K[0, i])
        for r in range(DK.shape[0]):
            F[3 + r, i] = h * DK[r, i]


@_njit
def _dense_coefficients(F, DK, K, h, y_old, y):  # pragma: no cover - compiled
    """:func:`_coefficients` as an entry point (the interpolant of ``dense_output()``)."""
    _coefficients(F, DK, K, h, y_old, y)


@_inline
def _interpolant(F, y_old, x, i):  # pragma: no cover - compiled
    """Component i of the interpolant at x = (t - t_old) / h (scipy's nested form)."""
    p = F.shape[0]
    acc = 0.0
    for r in range(p):
        acc += F[p - 1 - r, i]
        if r % 2 == 0:
            acc *= x
        else:
            acc *= 1 - x
    return acc + y_old[i]


@_njit
def _dense_values(F, y_old, t_old, h, ts):  # pragma: no cover - compiled
    """The interpolant at the times ts, as an (n, len(ts)) array (scipy's nested form)."""
    n = y_old.shape[0]
    out = np.empty((n, ts.shape[0]))
    for k in range(ts.shape[0]):
        x = (ts[k] - t_old) / h
        for i in range(n):
            out[i, k] = _interpolant(F, y_old, x, i)
    return out


@_njit
def _keep(P, S, m, K, y_old, y, h, t_old, k, j):  # pragma: no cover - compiled
    """Step m held: P[m] = (K, y_old, y) by rows, S[m] = (h, t_old, k, j)."""
    nk = K.shape[0]
    for r in range(nk):
        for i in range(K.shape[1]):
            P[m, r, i] = K[r, i]
    for i in range(y.shape[0]):
        P[m, nk, i] = y_old[i]
        P[m, nk + 1, i] = y[i]
    S[m, 0] = h
    S[m, 1] = t_old
    S[m, 2] = k
    S[m, 3] = j


@_njit
def _fill_steps(DK, P, S, t_out, out):  # pragma: no cover - compiled
    """The samples of several steps: for step j, P[j] holds its stages K (rows 0 to 15),
    y_old and y (rows 16, 17), DK[j] = D @ K and S[j] = (h, t_old, k, k_end) (the rows as
    exact floats); out[k:k_end] are its interpolant (as :func:`_dense_values`) at
    t_out[k:k_end]."""
    n = P.shape[2]
    F = np.empty((DK.shape[1] + 3, n))
    row = P.shape[1] - 2
    for j in range(P.shape[0]):
        h, t_old = S[j, 0], S[j, 1]
        y_old = P[j, row]
        _coefficients(F, DK[j], P[j], h, y_old, P[j, row + 1])
        for k in range(int(S[j, 2]), int(S[j, 3])):
            x = (t_out[k] - t_old) / h  # h = t - t_old, scipy's DenseOutput.h
            for i in range(n):
                out[k, i] = _interpolant(F, y_old, x, i)


class LeanDop853DenseOutput(Dop853DenseOutput):
    """scipy's DOP853 interpolant over one step, evaluated by one compiled call.

    ``sol(t)`` for a scalar t gives the state (n,), for times (k,) the states (n, k), as
    scipy's; the values are those of :class:`scipy.integrate._ivp.rk.Dop853DenseOutput`.
    """

    def _call_impl(self, t: np.ndarray) -> np.ndarray:
        if t.ndim == 0:
            ts = np.array([float(t)])
            return _dense_values(self.F, self.y_old, float(self.t_old), float(self.h), ts)[:, 0]
        ts = np.ascontiguousarray(t, dtype=float)
        return _dense_values(self.F, self.y_old, float(self.t_old), float(self.h), ts)


class LeanDOP853(DOP853):
    """``scipy.integrate.DOP853`` with the NumPy work around its stages trimmed.

    Same constructor, attributes and results as the parent, bit for bit (identical ``nfev``,
    accepted and rejected steps, states and dense output); see the module docstring for the
    equations and for what is done differently. Complex or vectorised problems run the
    parent's code.
    """

    t: float
    y: np.ndarray
    h_abs: float

    def __init__(self, fun: Any, t0: float, y0: Any, t_bound: float, *args: Any, **kw: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, *args, **kw)
        self._raw_fun = fun
        self._lean = self.y.dtype == np.float64 and not self.vectorized
        n_st = self.n_stages
        K = self.K_extended
        # the operands of scipy's own products, made once: K[:s].T and the rows a[:s]
        self._kt = [K[:s].T for s in range(K.shape[0] + 1)]
        self._rows = [np.array(self.A[s, :s], dtype=float) for s in range(n_st)]
        c = [float(c) for c in self.C]
        self._stages = [(s, self._kt[s], self._rows[s], c[s]) for s in range(1, n_st)]
        # the extra stages of the dense output: (row, K[:row].T, a[:row], c)
        self._extra = [
            (s, self._kt[s], np.array(a[:s], dtype=float), float(c))
            for s, (a, c) in enumerate(zip(self.A_EXTRA, self.C_EXTRA, strict=True), n_st + 1)
        ]
        # the field at many states (the engine's fused field): the extra stages of the steps
        # held are then evaluated together, at the flush
        self._many = getattr(fun, "many", None) if self._lean else None
        self._pending = _Pending(self.D, self.n, None if self._many is None else self._extra_held)
        atol = np.asarray(self.atol, dtype=float)
        self._atol = np.full(self.n, float(atol)) if atol.ndim == 0 else atol.copy()
        self._rtol = float(self.rtol)

    def _eval(self, t: float, y: np.ndarray) -> np.ndarray:
        """f(t, y) as a float64 array of y's shape (one count): scipy's ``np.asarray``, and
        the shape a row of K gives it (a list, or a scalar where n = 1, become (n,))."""
        self.nfev += 1
        f = self._raw_fun(t, y)
        if type(f) is not np.ndarray or f.dtype != np.float64 or f.shape != y.shape:
            f = np.array(np.broadcast_to(np.asarray(f, dtype=float), y.shape))
        return f

    def _rk_step(self, t: float, y: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """The stages of one step into K (last row f(t + h, y_new)); returns (y_new, f_new).

        Stage s is ``y + np.dot(K[:s].T, a[:s]) * h``, scipy's product and operations; the
        stage values go straight into K (the same conversion as scipy's ``np.asarray``).
        """
        K, fun = self.K, self._raw_fun
        K[0] = self.f
        self.nfev += self.n_stages - 1
        for s, kt, a, c in self._stages:
            dy = kt.dot(a)
            _add_scaled(dy, h, y)
            K[s] = fun(t + c * h, dy)
        y_new = self._kt[self.n_stages].dot(self.B)
        _add_scaled(y_new, h, y)
        f_new = self._eval(t + h, y_new)
        K[self.n_stages] = f_new
        return y_new, f_new

    def _error(self, h: float, y: np.ndarray, y_new: np.ndarray) -> float:
        """DOP853's error norm of the step, as scipy's ``_estimate_error_norm``."""
        kt = self._kt[self.n_stages + 1]
        e5, e3 = kt.dot(self.E5), kt.dot(self.E3)
        _scaled_errors(e5, e3, y, y_new, self._rtol, self._atol)
        n5 = math.sqrt(e5.dot(e5)) ** 2  # np.linalg.norm(e5) ** 2
        n3 = math.sqrt(e3.dot(e3)) ** 2
        if n5 == 0 and n3 == 0:
            return 0.0
        return abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * self.n)

    def _step_impl(self) -> tuple[bool, str | None]:
        if not self._lean:
            return super()._step_impl()
        t, y = self.t, self.y
        direction, t_bound, max_step = self.direction, self.t_bound, self.max_step
        min_step = 10 * abs(math.nextafter(t, direction * math.inf) - t)
        h_abs = self.h_abs
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step
        rejected = False
        exponent = self.error_exponent
        while True:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP
            t_new = t + h_abs * direction
            if direction * (t_new - t_bound) > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            y_new, f_new = self._rk_step(t, y, h)
            err = self._error(h, y, y_new)
            if err < 1:
                factor = MAX_FACTOR if err == 0 else min(MAX_FACTOR, SAFETY * err**exponent)
                h_abs *= min(1, factor) if rejected else factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY * err**exponent)
            rejected = True
        self.h_previous = h
        self.y_old = y
        self.t = t_new
        self.y = y_new
        self.h_abs = h_abs
        self.f = f_new
        return True, None

    def _dense_output_impl(self) -> Dop853DenseOutput:
        if not self._lean:
            return super()._dense_output_impl()
        self._extra_stages()
        K = self.K_extended
        F = np.empty((self.D.shape[0] + 3, self.n))
        _dense_coefficients(F, self.D.dot(K), K, self.h_previous, self.y_old, self.y)
        return LeanDop853DenseOutput(self.t_old, self.t, self.y_old, F)

    def _extra_stages(self) -> None:
        """The three extra stages of the dense output into ``K_extended`` (three counts)."""
        K, h, t_old, y_old = self.K_extended, self.h_previous, self.t_old, self.y_old
        fun = self._raw_fun
        self.nfev += len(self._extra)
        for s, kt, a, c in self._extra:
            dy = kt.dot(a)
            _add_scaled(dy, h, y_old)
            K[s] = fun(t_old + c * h, dy)  # scipy's np.asarray, by the row's assignment

    def _stages_of_held_step(self) -> None:
        """The extra stages of the step about to be held: made now, or (with ``fun.many``)
        counted now and made at the flush with those of the other steps held."""
        if self._many is None:
            self._extra_stages()
        else:
            self.nfev += len(self._extra)

    def _extra_held(self, P: np.ndarray, S: np.ndarray) -> None:
        """The three extra stages of every step held (blocks P (m, 18, n), scalars S (m, 4)
        of :class:`_Pending`) into their rows 13-15, stage after stage: scipy's product
        ``np.dot(K[:s].T, a[:s])`` of every step by one stacked ``np.matmul`` (the same BLAS
        call for each block, so the same bits), ``y_old + dy h`` in one compiled call, and
        the field at all the steps' stage states in one call of ``fun.many``."""
        many = cast("Callable[[np.ndarray, np.ndarray], np.ndarray]", self._many)
        h, t_old = S[:, 0], S[:, 1]
        y_old = P[:, self.K_extended.shape[0]]
        for s, _, a, c in self._extra:
            dy = np.matmul(P[:, :s].transpose(0, 2, 1), a)
            _add_scaled_rows(dy, h, y_old)
            P[:, s] = many(t_old + c * h, dy)

    def sample_into(self, t_out: np.ndarray, k: int, t_hi: float, out: np.ndarray) -> int:
        """The dense output of the last step written into rows: ``out[j] = y(t_out[j])`` for
        j = k, k+1, ... while ``t_out[j] <= t_hi`` (t_out increasing, inside the step);
        returns the j after the last one written.

        The values and the evaluations (three, none where no sample falls in the step) are
        those of ``dense_output()(t_out[j])`` bit for bit, without the interpolant object.
        """
        if not self._lean or self.t == self.t_old:
            return self._sample_scipy(t_out, k, t_hi, out)
        j = k + int(np.searchsorted(t_out[k:], t_hi, side="right"))
        if j > k:
            self._pending.into(t_out, out)
            self._stages_of_held_step()
            pend = self._pending
            pend.hold(self.K_extended, self.y_old, self.y, self.h_previous, self.t_old, k, j)
            pend.flush()
        return j

    def sample_later(self, t_out: np.ndarray, k: int, t_hi: float, out: np.ndarray) -> int:
        """:meth:`sample_into` with the rows written later: the three extra evaluations of
        the step now (with ``fun.many``: at the flush, for all the steps held together),
        the arithmetic (``np.dot(D, K)`` and the interpolant) at the next
        :meth:`flush_samples` for every step held, one after the other, in one compiled
        call (a call into other arrays flushes first). Returns the j after the last row it
        will write; ``nfev`` counts the three evaluations at once. ``t_out`` is read once
        (keep it unchanged while sampling into it) and ``out`` written at the flush.
        """
        pend = self._pending
        if t_out is not pend.source:  # a new grid (the lean path alone reads one)
            if not self._lean:
                return self._sample_scipy(t_out, k, t_hi, out)
            pend.read(t_out)
        if self.t == self.t_old:
            return self._sample_scipy(t_out, k, t_hi, out)
        j = bisect.bisect_right(pend.times, t_hi, k)
        if j > k:
            if out is not pend.out or t_out is not pend.t_out:
                pend.into(t_out, out)
            self._stages_of_held_step()
            # the step held (pend.hold inlined: one compiled call a step)
            m = pend.m
            _keep(pend.blocks, pend.scalars, m, self.K_extended, self.y_old, self.y,
                  self.h_previous, self.t_old, k, j)  # fmt: skip
            pend.m = m = m + 1
            if m == pend.CAPACITY:
                pend.flush()
        return j

    def flush_samples(self) -> None:
        """Write the rows of the steps held by :meth:`sample_later`."""
        self._pending.flush()

    def _sample_scipy(self, t_out: np.ndarray, k: int, t_hi: float, out: np.ndarray) -> int:
        """The samples of the step from scipy's own ``dense_output()``."""
        j = k
        while j < t_out.shape[0] and t_out[j] <= t_hi:
            j += 1
        if j > k:
            out[k:j] = np.asarray(self.dense_output()(t_out[k:j]), dtype=float).T
        return j


class _Pending:
    """The steps of :meth:`LeanDOP853.sample_later` whose samples are not written yet: per
    step its stages K and ends (y_old, y) in one (18, n) block and (h, t_old, k, k_end), in
    arrays made when the first destination is set."""

    #: steps held at most (a flush writes them all; 128 blocks of a state of 6 take 110 kB,
    #: and a flush's fixed cost, about 45 us with the extra stages, is shared by 128 steps)
    CAPACITY = 128

    def __init__(
        self,
        D: np.ndarray,
        n: int,
        stages: Callable[[np.ndarray, np.ndarray], None] | None = None,
    ) -> None:
        self.D, self.n_k, self.n = D, D.shape[1], n
        self.stages = stages  # the extra stages of the steps held, made at the flush
        self.m = 0  # steps held, in the first m entries of:
        self.blocks = np.empty((0, self.n_k + 2, n))  # (K, y_old, y) a step
        self.scalars = np.empty((0, 4))  # (h, t_old, k, k_end)
        self.t_out: np.ndarray | None = None  # where the steps held write
        self.out: np.ndarray | None = None
        self.source: np.ndarray | None = None  # the times of sample_later, as floats
        self.times: list[float] = []

    def read(self, t_out: np.ndarray) -> None:
        """The sample times of :meth:`LeanDOP853.sample_later` as floats (for bisect)."""
        self.source, self.times = t_out, t_out.tolist()

    def into(self, t_out: np.ndarray, out: np.ndarray) -> None:
        """The next step held writes out[k:j] at t_out[k:j] (other arrays: flush first)."""
        if t_out is not self.t_out or out is not self.out:
            self.flush()
            self.t_out, self.out = t_out, out
        if self.blocks.shape[0] == 0:  # the first destination: the arrays of the steps
            self.blocks = np.empty((self.CAPACITY, self.n_k + 2, self.n))
            self.scalars = np.empty((self.CAPACITY, 4))

    def hold(
        self,
        K: np.ndarray,
        y_old: np.ndarray,
        y: np.ndarray,
        h: float,
        t_old: float,
        k: int,
        j: int,
    ) -> None:
        """Keep the step (flushing when :attr:`CAPACITY` steps are held); after
        :meth:`into`."""
        _keep(self.blocks, self.scalars, self.m, K, y_old, y, h, t_old, k, j)
        self.m += 1
        if self.m == self.CAPACITY:
            self.flush()

    def flush(self) -> None:
        """Write the samples of the steps held (``np.dot(D, K)`` a step, as scipy's)."""
        m = self.m
        if m == 0:
            return
        P = self.blocks[:m]
        if self.stages is not None:
            self.stages(P, self.scalars[:m])
        # np.dot(D, K) of each step: matmul makes the same BLAS call (gemm; gemv where
        # n = 1) with the same arguments for every (16, n) block, one after the other
        DK = np.matmul(self.D, P[:, : self.n_k])
        _fill_steps(DK, P, self.scalars[:m], self.t_out, self.out)
        self.m = 0
