"""The result of a closed-loop run: :class:`Trajectory`, the signals sampled at times ``t``.

The arrays every controller gives (t, q, v, xi, q_star) are filled when the run ends; the
torque and acceleration at the samples (tau, qdd) and the signals of the PID-PBC (z1, z2, u,
y_d, K, det_K, H_d, U, from the controller's optional ``signal_batch`` or ``diagnostics``
member, see :mod:`pidpbc_pin.simulation.protocol`; ``None`` for a controller without one) are
evaluated on first access (:data:`LAZY`), each one when it is first read, from one pass of
Pinocchio calls over the samples that the signals share, so a run whose signals are never
read does not pay for them. Pickling or saving a trajectory evaluates them first. They are
functions of the recorded states and of the controller objects, which must not be changed
in between.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .._files import _checked, atomic_write, read_npz
from .._lazy import LazyModule
from ..errors import ConfigurationError, ExtraUnavailable
from ..protocols import FloatArray
from ..validation import finite_real
from .protocol import Controller

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr
else:
    pd = LazyModule("pandas", hint="pip install 'pidpbc_pin[pandas]'")
    xr = LazyModule("xarray", hint="pip install 'pidpbc_pin[xarray]'")

__all__ = [
    "CONVERGENCE_Q_TOL",
    "CONVERGENCE_V_TOL",
    "DIAGNOSTICS",
    "LAZY",
    "SETTLE_FRACTION",
    "STATUSES",
    "Convergence",
    "LimitReport",
    "Trajectory",
]

#: Possible values of :attr:`Trajectory.status`.
STATUSES = (
    "success",
    "singular_gain",
    "left_domain",
    "diverged",
    "nan",
    "integration_failed",
)

#: Fields filled from the controller's ``diagnostics`` member (``None`` without one).
DIAGNOSTICS = ("u", "z1", "z2", "y_d", "K", "det_K", "H_d", "U")
#: Fields a run evaluates on first access of any of them.
LAZY = ("tau", "qdd") + DIAGNOSTICS

#: Default tolerance of :meth:`Trajectory.is_converged` on the regulation error
#: :math:`\max_i |q_i(t) - q^\star_i|` [rad] or [m]: the tolerance of
#: :func:`~pidpbc_pin.basin_map` and of :func:`~pidpbc_pin.compare`'s nominal runs, about
#: 0.06 deg on a joint angle and 1 mm on a cart.
CONVERGENCE_Q_TOL = 1e-3
#: Default tolerance of :meth:`Trajectory.is_converged` on the velocity
#: :math:`\max_i |\dot q_i(t)|` [rad/s] or [m/s]: ten times :data:`CONVERGENCE_Q_TOL` per
#: second, which an exponential decay :math:`e^{-\lambda t}` inside the position tolerance
#: meets for any rate :math:`\lambda \le 10` 1/s.
CONVERGENCE_V_TOL = 1e-2
#: The final stretch over which a converged run stays within both tolerances: this fraction
#: of the duration of its last constant-set-point segment (the last 10 %).
SETTLE_FRACTION = 0.1


@dataclass(frozen=True)
class Convergence:
    """Whether a run converged to its last set point (:meth:`Trajectory.convergence`).

    A run **converged** when all of these hold:

    - it reached ``t_final`` (``status == "success"``; a run that stopped never converged);
    - over the final stretch ``[t_end - window, t_end]`` of its last constant-set-point
      segment, every sample has :math:`\\max_i |q_i - q^\\star_i| \\le` ``q_tol`` (the
      band is left for the last time before that stretch:
      :meth:`Trajectory.settling_time` with ``absolute=q_tol``, measured on that segment) and
      :math:`\\max_i |\\dot q_i| \\le` ``v_tol``; hence also at ``t_end``.

    Attributes:
        converged: the verdict (``None``: the set point is not finite, nothing to reach).
        final_error: :math:`\\max_i |q_i(t_{end}) - q^\\star_i|` [rad]/[m].
        final_velocity: :math:`\\max_i |\\dot q_i(t_{end})|` [rad/s]/[m/s].
        q_tol, v_tol: the tolerances [rad]/[m], [rad/s]/[m/s].
        window: length of the final stretch [s].
        settled_at: time [s] after which the position stays within ``q_tol`` (``inf``: it
            does not by ``t_end``; ``nan``: not measured).
        status: the run's :attr:`Trajectory.status` (why it ended).
    """

    converged: bool | None
    final_error: float
    final_velocity: float
    q_tol: float
    v_tol: float
    window: float
    settled_at: float
    status: str

    def __bool__(self) -> bool:
        return bool(self.converged)

    @property
    def reason(self) -> str:
        """Why the verdict is what it is, one sentence."""
        tol = f"(tolerance {self.q_tol:g} on |q - q*|, {self.v_tol:g} on |qdot|"
        tol += f" over the last {self.window:.3g} s)"
        err = f"final error {self.final_error:.3g}, final velocity {self.final_velocity:.3g} {tol}"
        if self.converged:
            return f"converged: {err}, within the band since t = {self.settled_at:.4g} s"
        if self.converged is None:
            return "no finite set point: convergence is undefined"
        if self.status != "success":
            return f"did not converge: the run stopped ({self.status}); {err}"
        if self.final_error > self.q_tol:
            return f"did not converge: {err}"
        if self.final_velocity > self.v_tol:
            return f"did not converge: still moving, {err}"
        return f"did not converge: not settled over the final stretch, {err}"

    def __str__(self) -> str:
        return self.reason


@dataclass(frozen=True)
class LimitReport:
    """How a signal of the run compares with its limits (torque or velocity).

    Attributes:
        limits: the limit of each column [N], [N m], [m/s] or [rad/s] (``inf``: none).
        count: samples (continuous run) or controller ticks (sampled data) at which some
            column exceeded its limit; for torques, the commanded torque (then clipped).
        peak_ratio: largest ``|signal| / limit`` per column over the run (0 where the limit
            is ``inf``); above 1 the limit was exceeded.
        over: number of such events per column.
        unit: ``"samples"`` or ``"ticks"``: what :attr:`count` counts.
    """

    limits: np.ndarray
    count: int
    peak_ratio: np.ndarray
    over: np.ndarray
    unit: str = "samples"

    @property
    def exceeded(self) -> bool:
        """Some column went beyond its limit at least once."""
        return self.count > 0

    def to_dict(self) -> dict[str, list[float] | list[int] | int | str]:
        """JSON-serialisable summary."""
        arrays = {"limits": float, "peak_ratio": float, "over": int}
        out = {k: [kind(x) for x in getattr(self, k)] for k, kind in arrays.items()}
        return {**out, "count": int(self.count), "unit": self.unit}


def limit_report(signal: np.ndarray, limits: np.ndarray, unit: str) -> LimitReport:
    """:class:`LimitReport` of ``signal`` (N, k) against ``limits`` (k,); rows are events."""
    signal = np.abs(np.asarray(signal, dtype=float)).reshape(len(signal), -1)
    limits = np.asarray(limits, dtype=float)
    finite = np.isfinite(limits)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(finite, signal / np.where(finite, limits, 1.0), 0.0)
    over_rows = ratio > 1.0
    peak = ratio.max(axis=0) if len(ratio) else np.zeros(limits.shape)
    return LimitReport(
        limits.copy(), int(np.any(over_rows, axis=1).sum()), peak, over_rows.sum(axis=0), unit
    )


@dataclass(repr=False, eq=False)
class Trajectory:
    """Result of :func:`simulate`: the closed-loop signals sampled at the times ``t``.

    Every array has one row per sample. At a set-point change the trajectory holds **two**
    samples at the same instant: the left limit (old set point, :math:`z_1` before its jump)
    and the right limit (new set point, :math:`z_1` after the jump); :meth:`segments` splits
    there. ``q``, ``v`` are continuous across the change; ``z1``, ``tau``, ``u``, ``H_d``,
    ``U`` and ``q_star`` jump.

    Attributes:
        t: sample times (N,) [s], non-decreasing.
        q: configuration (N, n) [m] or [rad], order ``coordinate_names``.
        v: velocity :math:`\\dot q` (N, n) [m/s] or [rad/s].
        qdd: acceleration :math:`\\ddot q` (N, n), from ``pin.aba`` with the applied tau.
        tau: actuated forces applied (N, m) [N] or [N m] (held values with a
            ``control_period``).
        u: the paper's input :math:`u = \\tau - \\nabla V_a(q_a)` (eq. (4) [utau]), or
            :math:`u = \\tau` for the variant without cancellation (Prop. 4) (N, m).
        z1: PID integrator state (N, m) (eq. (11) [pidcon1]).
        z2: filter state of eq. (17) [appdif] (N, m), ``None`` for the exact derivative.
        y_d: the controller's output :math:`y_d = k_a \\dot q_a + (k_a - k_u)
            m_{aa}^{-1} m_{au} \\dot q_u` (eq. (13) [yd1]) (N, m).
        K: nonlinear gain :math:`K(q_u)` of eq. (15) [bark0] (N, m, m).
        det_K: :math:`\\det K(q_u)` (N,).
        H_d: Lyapunov function :math:`H_d(q, \\dot q)` of the set point in force (eq. (33) [tilhd]).
        U: storage function :math:`U(q, \\dot q, z_1)` of eq. (28) [u]; along the continuous closed
            loop :math:`\\dot U = -|y_d|^2_{K_P}` (eq. (29) [dotu]).
        q_star: set point in force at each sample (N, n).
        dissipation: :math:`\\int_0^t |y_d|^2_{K_P}\\, ds` integrated as an extra state
            (N,), when ``simulate(..., record_dissipation=True)``; else ``None``.
        status: one of :data:`STATUSES`.
        message: human-readable outcome, naming the time and state of any stop.
        coordinate_names: joint name of each column of q.
        robot_name: name of the robot.
        setpoint_times: instants [s] of the set-point changes applied.
        control_period: sampling period [s] of the sampled-data controller, or ``None``.
        form: ``"integrator"`` or ``"static"`` (see :func:`simulate`).
        nfev: number of evaluations of the closed-loop vector field.
        wall_time: wall-clock time of the integration [s].
        controller: the controller of the first set point (``None`` after :meth:`load_npz`).
        xi: the controller state :math:`\\xi` of the protocol (N, ``state_size``), as held
            by the controller at each sample.
        tau_command: the torque the controller asked for (N, m), when ``torque_limits``
            clip it (``tau`` is then the applied torque); else ``None``.
        disturbance: the matched disturbance torque added to tau (N, m) [N] or [N m], or
            ``None``.
        torque_saturation: :class:`LimitReport` of the commanded torque against
            ``torque_limits`` (count of saturated samples or ticks, peak ratio), or ``None``.
        velocity_limit: :class:`LimitReport` of :math:`|\\dot q|` against the plant's URDF
            velocity limits (reported, never enforced), or ``None`` when it has none.
        plant_name: name of the robot that moved (``robot_name`` is the controller's model).
        engine: the physics engine that moved it (``"pinocchio"``).

    The PID-PBC fields (``u``, ``z1``, ``z2``, ``y_d``, ``K``, ``det_K``, ``H_d``, ``U``) are
    ``None`` for a controller without a ``diagnostics`` member.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    u: np.ndarray | None
    z1: np.ndarray | None
    z2: np.ndarray | None
    y_d: np.ndarray | None
    K: np.ndarray | None
    det_K: np.ndarray | None
    H_d: np.ndarray | None
    U: np.ndarray | None
    q_star: np.ndarray
    dissipation: np.ndarray | None = None
    status: str = "success"
    message: str = ""
    coordinate_names: tuple[str, ...] = ()
    robot_name: str = ""
    setpoint_times: tuple[float, ...] = ()
    control_period: float | None = None
    form: str = "integrator"
    nfev: int = 0
    wall_time: float = float("nan")
    controller: Controller | None = field(default=None, compare=False)
    xi: np.ndarray | None = None
    tau_command: np.ndarray | None = None
    disturbance: np.ndarray | None = None
    torque_saturation: LimitReport | None = None
    velocity_limit: LimitReport | None = None
    plant_name: str = ""
    engine: str = "pinocchio"
    _deferred: Callable[[str], Mapping[str, FloatArray | None]] | None = field(
        default=None, compare=False
    )

    #: The array fields (np.ndarray, or None), in field order.
    _ARRAYS = tuple(k for k, v in __annotations__.items() if v.startswith("np."))

    # ------------------------------------------------------------------ lazy diagnostics
    def __post_init__(self) -> None:
        if self._deferred is not None:
            for name in LAZY:  # read through __getattr__ until evaluated
                self.__dict__.pop(name, None)

    def __getattr__(self, name: str) -> FloatArray | None:
        # only called when normal lookup fails: a deferred signal not yet evaluated
        d = object.__getattribute__(self, "__dict__")
        if name in LAZY and d.get("_deferred") is not None:
            self._evaluate_diagnostics(name)
            return d[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _evaluate_diagnostics(self, part: str = "all") -> None:
        """Evaluate the deferred signal ``part`` (a name of :data:`LAZY`), or all of them
        (``"all"``); values the evaluation returns besides are kept too."""
        d = self.__dict__
        values = d["_deferred"](part)
        for name in LAZY:
            if name not in d and (part == "all" or name == part or name in values):
                d[name] = values.get(name)
        if all(name in d for name in LAZY):
            d["_deferred"] = None

    @property
    def diagnostics_pending(self) -> bool:
        """True while the signals of :data:`LAZY` have not been evaluated yet."""
        return self.__dict__.get("_deferred") is not None

    def __getstate__(self) -> dict[str, Any]:
        if self.diagnostics_pending:
            self._evaluate_diagnostics()
        return dict(self.__dict__)  # restored by pickle's default, __dict__.update

    def _arrays(self) -> dict[str, Any]:  # np.ndarray or None each
        return {name: getattr(self, name) for name in self._ARRAYS}

    # ------------------------------------------------------------------ basics
    @property
    def success(self) -> bool:
        """True when the run reached ``t_final`` without a stop event; it says nothing of
        where the run ended (:attr:`converged` does)."""
        return self.status == "success"

    @property
    def t_end(self) -> float:
        """Last sample time [s]: ``t_final`` on success, the stop time otherwise."""
        return float(self.t[-1])

    @property
    def real_time_factor(self) -> float:
        """Simulated time over wall-clock time of the integration (> 1: faster than real time)."""
        return self.t_end / self.wall_time if self.wall_time > 0 else float("inf")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __repr__(self) -> str:
        word = {True: "converged", False: "did not converge", None: "no set point"}
        return (
            f"Trajectory({self.robot_name!r}, status={self.status!r} "
            f"({word[self.convergence().converged]}), N={len(self)}, "
            f"t=[{self.t[0]:.4g}, {self.t[-1]:.4g}] s, coordinates={list(self.coordinate_names)})"
        )

    def _index(self, coordinates: Iterable[str | int] | str | int | None) -> list[int]:
        n, names = self.q.shape[1], list(self.coordinate_names)
        coordinates = range(n) if coordinates is None else coordinates
        index = {name: i for i, name in enumerate(names)} | {i: i % n for i in range(-n, n)}
        out = []
        for c in [coordinates] if isinstance(coordinates, (str, int, np.integer)) else coordinates:
            if not isinstance(c, (str, int, np.integer)) or c not in index:
                raise ConfigurationError(
                    f"unknown coordinate {c!r}; coordinates are {names} (or their indices in "
                    f"[{-n}, {n}))"
                )
            out.append(index[c])
        return out

    # ------------------------------------------------------------------ analysis
    def final_error(self) -> np.ndarray:
        """Regulation error at the last sample, :math:`q(t_{end}) - q^\\star(t_{end})` (n,)."""
        return self.q[-1] - self.q_star[-1]

    @property
    def converged(self) -> bool:
        """True when the run converged to its last set point with the default tolerances
        (:data:`CONVERGENCE_Q_TOL` on |q - q*|, :data:`CONVERGENCE_V_TOL` on |qdot|, over the
        last :data:`SETTLE_FRACTION` of the last segment); see :meth:`convergence`.

        Separate from :attr:`status` (why the run ended): a run that reached ``t_final``
        (:attr:`success`) may not have converged; a run that stopped never did. False also
        when the set point is not finite (:meth:`convergence` says ``None`` there).
        """
        return bool(self.convergence().converged)

    def is_converged(
        self, q_tol: float | None = None, v_tol: float | None = None, window: float | None = None
    ) -> bool:
        """:attr:`converged` with other tolerances (``None``: the default of each); the
        arguments are those of :meth:`convergence`."""
        return bool(self.convergence(q_tol, v_tol, window).converged)

    def convergence(
        self, q_tol: float | None = None, v_tol: float | None = None, window: float | None = None
    ) -> Convergence:
        """Whether the run converged to its last set point, with the numbers (a
        :class:`Convergence`).

        Args:
            q_tol: tolerance on :math:`\\max_i |q_i - q^\\star_i|` [rad]/[m] (default
                :data:`CONVERGENCE_Q_TOL`).
            v_tol: tolerance on :math:`\\max_i |\\dot q_i|` [rad/s]/[m/s] (default
                :data:`CONVERGENCE_V_TOL`).
            window: the final stretch [s] over which both must hold (default
                :data:`SETTLE_FRACTION` times the duration of the last constant-set-point
                segment; at most that duration).

        Only the recorded samples t, q, v and q_star are read (no lazy signal is evaluated),
        so a trajectory read back with :meth:`load_npz` gives the same verdict. The error is
        taken coordinate by coordinate, without wrapping angles: a pendulum that turned
        once and rests at q* + 2 pi did not converge to q*.

        Raises:
            ConfigurationError: a tolerance or window that is not a finite number > 0.
        """
        q_tol = CONVERGENCE_Q_TOL if q_tol is None else _positive("q_tol", q_tol)
        v_tol = CONVERGENCE_V_TOL if v_tol is None else _positive("v_tol", v_tol)
        window = None if window is None else _positive("window", window)
        t, q, v, q_star = self.t, self.q, self.v, self.q_star
        start = _cuts(t)[-2]  # the last constant-set-point segment
        seg_t = t[start:]
        duration = float(seg_t[-1] - seg_t[0]) if seg_t.size else 0.0
        win = SETTLE_FRACTION * duration if window is None else min(window, duration)
        target = q_star[-1]
        err = float(np.max(np.abs(q[-1] - target))) if q.shape[1] else 0.0
        vel = float(np.max(np.abs(v[-1]))) if v.shape[1] else 0.0
        if not np.all(np.isfinite(target)):
            return Convergence(None, err, vel, q_tol, v_tol, win, math.nan, self.status)
        settled_at = math.nan
        ok = self.status == "success" and seg_t.size >= 2 and duration > 0
        if ok:
            e = np.abs(q[start:] - target)
            settled_at = float(seg_t[0] + _settle_time(seg_t, e, np.full(e.shape[1], q_tol)))
            tail = seg_t >= seg_t[-1] - win
            ok = bool(
                err <= q_tol  # False for NaN and inf: q_tol is finite
                and settled_at <= seg_t[-1] - win
                and np.all(np.abs(v[start:][tail]) <= v_tol)
            )
        return Convergence(ok, err, vel, q_tol, v_tol, win, settled_at, self.status)

    def settling_time(
        self,
        band: float = 0.02,
        coordinates: Iterable[str | int] | str | int | None = None,
        absolute: float | Sequence[float] | None = None,
        reference: str = "initial",
    ) -> float:
        """Time after which every chosen coordinate stays within a band of its final set point.

        With :math:`e_i(t) = q_i(t) - q^\\star_i(t_{end})` the error with respect to the
        **final** set point, coordinate i is inside when :math:`|e_i(t)| \\le b_i`, where

        - ``absolute=None``: :math:`b_i = \\text{band}\\cdot|e_i(t_0)|`, relative to the
          initial error (``reference="initial"``), or to the largest error
          :math:`\\max_t |e_i(t)|` (``reference="peak"``; use it for a coordinate that
          starts near its set point and is then excited, e.g. the pendulum of a
          cart-pendulum after a cart set-point change). A coordinate whose initial error is
          exactly 0 uses its largest error also with ``reference="initial"`` (a band of
          zero width would never be entered);
        - ``absolute=b`` (a number [m]/[rad], or one per chosen coordinate): :math:`b_i = b`.

        The crossing of the band between two samples is located by linear interpolation.

        Returns:
            :math:`t_s - t_0` [s], measured from the first sample (use :meth:`segments` to
            measure from a set-point change); ``0.0`` if the coordinates never leave the
            band; ``inf`` if the last sample is outside the band (never settles); ``nan``
            if the trajectory has fewer than two samples.
        """
        if len(self) < 2:
            return float("nan")
        check_settling(band, absolute, reference)
        idx = self._index(coordinates)
        e = np.abs(self.q[:, idx] - self.q_star[-1, idx])
        if absolute is not None:
            b = np.broadcast_to(np.asarray(absolute, dtype=float), (len(idx),))
        else:  # relative to the initial error, or to the largest one (also where e(t0) = 0)
            peak = e.max(axis=0)
            b = band * (np.where(e[0] > 0, e[0], peak) if reference == "initial" else peak)
        return _settle_time(self.t, e, b)

    def segments(self) -> list[Trajectory]:
        """Split at the set-point changes: one :class:`Trajectory` per constant set point.

        Each keeps absolute times; its first sample is the right limit at the change.
        """
        cuts = _cuts(self.t)
        return [self._slice(slice(a, b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]

    def _slice(self, sl: slice) -> Trajectory:
        kw: dict[str, Any] = {n: None if a is None else a[sl] for n, a in self._arrays().items()}
        t = kw["t"]
        inside = tuple(ts for ts in self.setpoint_times if t[0] < ts <= t[-1])
        return replace(self, **kw, setpoint_times=inside, _deferred=None)  # the same metadata

    def sample(self, t: float | Sequence[float] | np.ndarray) -> Trajectory:
        """The trajectory interpolated at times ``t`` [s] (scalar or array within the run).

        q and v use cubic Hermite interpolation with their recorded derivatives (v and qdd),
        the other signals linear interpolation, within each constant-set-point segment
        (right-continuous at a set-point change). ``q_star`` is the set point in force.
        """
        from scipy.interpolate import CubicHermiteSpline, make_interp_spline

        tq = np.atleast_1d(np.asarray(t, dtype=float))
        if tq.ndim != 1 or not np.all(np.isfinite(tq)):
            raise ConfigurationError(f"t must be finite times, got shape {tq.shape}")
        if tq.size and (tq.min() < self.t[0] or tq.max() > self.t[-1]):
            raise ConfigurationError(
                f"sample times must lie in [{self.t[0]:.6g}, {self.t[-1]:.6g}] s; got "
                f"[{tq.min():.6g}, {tq.max():.6g}]"
            )
        segs = self.segments()
        starts = np.array([s.t[0] for s in segs])
        which = np.clip(np.searchsorted(starts, tq, side="right") - 1, 0, len(segs) - 1)
        out = {
            n: None if a is None else np.empty(tq.shape + a.shape[1:])
            for n, a in self._arrays().items()
        }
        out["t"] = tq.copy()
        for k, seg in enumerate(segs):
            mask, ts = which == k, seg.t
            for name in self._ARRAYS[1:]:  # after t
                arr, dst = getattr(seg, name), out[name]
                if arr is None or dst is None:
                    continue
                if len(ts) == 1 or name == "q_star":  # constant within a segment
                    dst[mask] = arr[0]
                elif name in ("q", "v"):
                    deriv = seg.v if name == "q" else seg.qdd
                    dst[mask] = CubicHermiteSpline(ts, arr, deriv, axis=0)(tq[mask])
                else:  # piecewise linear
                    dst[mask] = make_interp_spline(ts, arr, k=1, axis=0)(tq[mask])
        return replace(self, **out, _deferred=None)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ files
    def save_npz(self, path: str | os.PathLike[str]) -> None:
        """Write every array and the metadata to a compressed ``.npz`` file.

        ``.npz`` is appended to a name without it (as :func:`numpy.savez` does), unless the
        target is an existing device or FIFO (``/dev/null``, a pipe), written to as named.
        A file is written to a temporary name beside it and renamed when complete, so an
        interrupted save never leaves a truncated file (:func:`pidpbc_pin._files.atomic_write`).

        Raises:
            ConfigurationError: ``path`` empty, a folder, or in a missing or unwritable
                folder (checked before writing).
        """
        path, _, direct = _checked(path, "path", create_parents=False)  # direct: a device, FIFO
        if not path.endswith(".npz") and not direct:
            path += ".npz"
        arrays = {n: a for n, a in self._arrays().items() if a is not None}
        meta: dict[str, Any] = {n: np.array(getattr(self, n)) for n in (*_NPZ_TEXT, *_NPZ_META)}
        meta["control_period"] = np.array(
            np.nan if self.control_period is None else self.control_period
        )
        with atomic_write(path, "wb", argument="path") as f:
            np.savez_compressed(f, **arrays, **meta)

    @classmethod
    def load_npz(cls, path: str | os.PathLike[str], *, max_bytes: int | None = None) -> Trajectory:
        """Read a file written by :meth:`save_npz` (the controller is not stored: ``None``).

        Args:
            path: the ``.npz`` file.
            max_bytes: largest total size [bytes] its arrays may declare (default
                :data:`pidpbc_pin._files.MAX_NPZ_BYTES`, 1 GiB). The archive's directory and
                each array's header are checked against it and against the sizes the file
                holds before any array is allocated (a zip bomb or a header claiming more
                samples than it holds is refused at once).

        Raises:
            TrajectoryFileError: the file is missing, not an ``.npz`` archive, truncated,
                declares more than ``max_bytes`` or arrays larger than their data, needs
                more memory than there is, or is an archive of something else (keys or
                shapes not those of a trajectory).
        """
        with read_npz(path, "path", required=_NPZ_REQUIRED, max_bytes=max_bytes) as (f, fail):
            kw: dict[str, Any] = {n: (f[n] if n in f else None) for n in cls._ARRAYS}
            _check_npz_shapes(kw, fail)
            cp = float(f["control_period"])
            text: dict[str, Any] = {n: str(f[n]) if n in f else _NPZ_TEXT[n] for n in _NPZ_TEXT}
            return cls(
                **kw,
                **text,
                coordinate_names=tuple(str(c) for c in f["coordinate_names"]),
                setpoint_times=tuple(float(x) for x in f["setpoint_times"]),
                control_period=None if math.isnan(cp) else cp,
                nfev=int(f["nfev"]),
                wall_time=float(f["wall_time"]),
            )

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (the layout of :meth:`to_csv`): every recorded signal of
        :attr:`TABLE_SIGNALS`, ``q[joint]``, ``tau[joint]``, ``K[i,j]``, ``xi[i]``, ``H_d``..."""
        return {"t": self.t, **self._table_columns(self._table_signals("all"))[0]}

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the samples as CSV, one row per sample, header ``t, q[joint], ...``.

        Values are written with 17 significant digits (float64 round trip). The file is
        written to a temporary name beside ``path`` and renamed when complete.
        """
        cols = self.columns()
        with atomic_write(path, "w", argument="path", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            w.writerows([repr(float(x)) for x in row] for row in np.column_stack([*cols.values()]))

    # ------------------------------------------------------------------ tables
    #: Signals of :meth:`to_pandas` and :meth:`to_xarray` when none are asked for.
    TABLE_DEFAULT = ("q", "v", "tau", "z1")
    #: Every signal :meth:`to_pandas` and :meth:`to_xarray` can hold, in column order.
    TABLE_SIGNALS = (
        "q",
        "v",
        "qdd",
        "q_star",
        "tau",
        "u",
        "z1",
        "z2",
        "y_d",
        "tau_command",
        "disturbance",
        "K",
        "det_K",
        "H_d",
        "U",
        "dissipation",
        "xi",
    )

    def _table_signals(self, signals: Iterable[str] | str | None) -> list[str]:
        """The signals asked for, checked: ``None`` the defaults a run has, ``"all"`` every
        one it has, else the names given (each must be recorded)."""
        if signals is None or (isinstance(signals, str) and signals == "all"):
            every = self.TABLE_DEFAULT if signals is None else self.TABLE_SIGNALS
            return [s for s in every if getattr(self, s) is not None]
        names = [signals] if isinstance(signals, str) else list(signals)
        for name in names:
            if not isinstance(name, str) or name not in self.TABLE_SIGNALS:
                raise ConfigurationError(
                    f"unknown signal {name!r}; expected 'all' or names of "
                    + ", ".join(self.TABLE_SIGNALS)
                )
            if getattr(self, name) is None:
                raise ConfigurationError(
                    f"this trajectory has no {name!r} (its controller or run records none)"
                )
        return list(dict.fromkeys(names))  # each once, in the order asked

    def _signal_units(self) -> dict[str, list[str]]:
        """Units of each column of the signals a robot gives a unit: per coordinate for q,
        q_star, v, qdd, per actuated coordinate for tau, u, tau_command, disturbance, ``J``
        for H_d, U and the dissipation. From the joint kinds of the controller's robot
        (``"rad or m"`` and so on when unknown, e.g. after :meth:`load_npz`)."""
        n, m = self.q.shape[1], self.tau.shape[1]
        kinds = tuple(getattr(getattr(self.controller, "robot", None), "joint_kinds", ()))
        ang = [k in ("revolute", "continuous") for k in kinds] if len(kinds) == n else [None] * n
        pos = [{True: "rad", False: "m", None: "rad or m"}[a] for a in ang]
        force = [{True: "N m", False: "N", None: "N m or N"}[a] for a in ang][n - m :]
        vel, acc = ([p.replace(" or ", f"{d} or ") + d for p in pos] for d in ("/s", "/s^2"))
        units = {"q": pos, "q_star": pos, "v": vel, "qdd": acc}
        units.update(dict.fromkeys(("tau", "u", "tau_command", "disturbance"), force))
        units.update(dict.fromkeys(("H_d", "U", "dissipation"), ["J"]))
        return units

    def _labels(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The names of q's columns (``q0, q1...`` when unknown) and of tau's (the last m)."""
        names = tuple(self.coordinate_names or (f"q{i}" for i in range(self.q.shape[1])))
        return names, names[len(names) - self.tau.shape[1] :]

    def _table_columns(self, signals: list[str]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
        """The columns of ``signals`` named as in :meth:`columns`, and their units."""
        names, act = self._labels()
        units = self._signal_units()
        cols: dict[str, np.ndarray] = {}
        col_units: dict[str, str] = {}
        for key in signals:
            arr = np.asarray(getattr(self, key))
            dims = TABLE_DIMS.get(key, ("actuated",))
            joints = {"coordinate": names, "actuated": act}.get(dims[0]) if len(dims) == 1 else None
            for idx in np.ndindex(arr.shape[1:]):  # q[joint], tau[joint]; K[i,j], xi[i]; H_d
                index = ",".join(map(str, idx)) if joints is None else joints[idx[0]]
                col = f"{key}[{index}]" if idx else key
                cols[col] = arr[(slice(None),) + idx]
                if key in units:
                    col_units[col] = units[key][idx[0] if idx else 0]
        return cols, col_units

    def to_pandas(self, signals: Iterable[str] | str | None = None) -> pd.DataFrame:
        """The samples as a :class:`pandas.DataFrame`: one row per sample, one column per
        signal and coordinate.

        The index is the time ``t`` [s], named ``"t [s]"``; at a set-point change it holds
        the instant twice (left and right limits, see the class docstring). Columns are named
        as in :meth:`columns` and :meth:`to_csv`: ``q[joint]``, ``v[joint]``, ``tau[joint]``
        (actuated joints), ``z1[joint]``, ``K[i,j]``, ``H_d``... ``df.attrs["units"]`` maps
        each column of a physical unit to it (``"rad"`` or ``"m"``, ``"rad/s"``, ``"N m"``
        or ``"N"``, ``"J"`` for H_d, U and the dissipation; from the robot's joint kinds,
        ``"rad or m"`` after :meth:`load_npz`); z1, z2, y_d, K and xi have the units the
        gains give them and no entry. ``df.attrs`` also holds ``robot_name``, ``status``,
        ``coordinate_names`` and ``actuated`` (the joints of the tau columns).

        Signals that a run evaluates on first access (:data:`LAZY`) are evaluated only when
        asked for.

        Args:
            signals: ``None`` for q, v, tau and z1 (z1 when the controller has one, e.g. not
                the LQR), ``"all"`` for every recorded signal of :attr:`TABLE_SIGNALS`, or a
                list of their names, e.g. ``["q", "H_d"]``.

        Returns:
            A new DataFrame (the data are copied).

        Raises:
            ExtraUnavailable: pandas is not installed (extra ``pidpbc_pin[pandas]``).
            ConfigurationError: an unknown signal, or one this trajectory did not record.
        """
        keys = self._table_signals(signals)
        try:
            import pandas as pd
        except ImportError as exc:
            raise ExtraUnavailable("pandas", "pandas", "Trajectory.to_pandas()", exc) from exc
        cols, units = self._table_columns(keys)
        index = pd.Index(np.array(self.t, dtype=float), name="t [s]")
        df = pd.DataFrame({k: np.array(v, dtype=float) for k, v in cols.items()}, index=index)
        names, act = self._labels()
        df.attrs.update(
            units=units,
            robot_name=self.robot_name,
            status=self.status,
            coordinate_names=names,
            actuated=act,
        )
        return df

    def to_xarray(self, signals: Iterable[str] | str | None = None) -> xr.Dataset:
        """The samples as an :class:`xarray.Dataset`, one variable per signal.

        Dimensions: ``t`` (the sample times [s], ``attrs["units"] = "s"``), ``coordinate``
        (``coordinate_names``, for q, v, qdd, q_star), ``actuated`` (the actuated joints,
        for tau, u, z1, z2, y_d, tau_command, disturbance), ``actuated_j`` (the second index
        of K) and ``xi_index`` (the controller state). Each variable's ``attrs["units"]`` is
        its unit when the robot fixes one (``"J"`` for H_d, U and the dissipation; for
        signals per coordinate the units in coordinate order, comma-separated when they
        differ, e.g. ``"rad, m"``). The dataset's attrs hold ``robot_name`` and ``status``.

        Args:
            signals: as for :meth:`to_pandas`.

        Raises:
            ExtraUnavailable: xarray is not installed (extra ``pidpbc_pin[xarray]``).
            ConfigurationError: an unknown signal, or one this trajectory did not record.
        """
        keys = self._table_signals(signals)
        try:
            import xarray as xr
        except ImportError as exc:
            raise ExtraUnavailable("xarray", "xarray", "Trajectory.to_xarray()", exc) from exc
        names, act = self._labels()
        # one unit a signal: the columns' own, or theirs in coordinate order when they differ
        units = {
            k: u[0] if len(set(u)) == 1 else ", ".join(u) for k, u in self._signal_units().items()
        }
        data: dict[str, Any] = {}
        for key in keys:
            arr = np.array(getattr(self, key), dtype=float)
            attrs = {"units": units[key]} if key in units else {}
            data[key] = xr.Variable(("t", *TABLE_DIMS.get(key, ("actuated",))), arr, attrs=attrs)
        coords: dict[str, Any] = {
            "t": xr.Variable(("t",), np.array(self.t, dtype=float), attrs={"units": "s"}),
            "coordinate": list(names),
            "actuated": list(act),
        }
        if "K" in keys:
            coords["actuated_j"] = list(act)
        return xr.Dataset(
            data, coords=coords, attrs={"robot_name": self.robot_name, "status": self.status}
        )


#: The dimensions of each signal of :attr:`Trajectory.TABLE_SIGNALS` after ``t`` (of the
#: others: ``actuated``, the last m coordinates).
TABLE_DIMS: dict[str, tuple[str, ...]] = {
    **dict.fromkeys(("q", "q_star", "v", "qdd"), ("coordinate",)),
    **dict.fromkeys(("det_K", "H_d", "U", "dissipation"), ()),
    "K": ("actuated", "actuated_j"),
    "xi": ("xi_index",),
}


def _settle_time(t: np.ndarray, e: np.ndarray, b: np.ndarray) -> float:
    """Time [s] from ``t[0]`` after which every column of ``e`` (N, k) stays within ``b``
    (k,): the last exit from the band, its crossing located by linear interpolation between
    samples; ``inf`` when the last sample is outside, 0 when no sample is."""
    t_s = t[0]
    for j in range(e.shape[1]):
        for k in np.flatnonzero(~(e[:, j] <= b[j]))[-1:]:  # the last sample outside (NaN is)
            if k == len(t) - 1:
                return float("inf")
            e0, e1 = e[k, j], e[k + 1, j]
            frac = (e0 - b[j]) / (e0 - e1) if e0 != e1 and math.isfinite(e0) else 1.0
            t_s = max(t_s, t[k] + frac * (t[k + 1] - t[k]))
    return float(t_s - t[0])


def check_settling(band: object, absolute: object, reference: object, what: str = "") -> None:
    """The bands of :meth:`Trajectory.settling_time` (``what``: a prefix of the messages):
    ``absolute`` finite and > 0, else ``band`` finite and > 0 and ``reference`` one of
    ``"initial"``, ``"peak"``."""
    if absolute is not None:
        bad = ConfigurationError(f"{what}absolute band must be finite and > 0, got {absolute!r}")
        try:
            b = np.asarray(absolute, dtype=float)
        except (TypeError, ValueError) as exc:  # text, a mapping
            raise bad from exc
        if np.any(b <= 0) or not np.all(np.isfinite(b)):
            raise bad
        return
    if not (finite_real(band) and cast(float, band) > 0):
        raise ConfigurationError(f"{what}band must be finite and > 0, got {band!r}")
    if reference not in ("initial", "peak"):
        raise ConfigurationError(f"{what}reference must be 'initial' or 'peak', got {reference!r}")


def _cuts(t: np.ndarray) -> list[int]:
    """The first sample of each constant-set-point segment (0, then the right limit of each
    set-point change, where a time repeats), then ``len(t)``."""
    return [0] + [int(i) + 1 for i in np.flatnonzero(np.diff(t) == 0.0)] + [len(t)]


def _positive(name: str, value: object) -> float:
    """A finite number > 0, else a :class:`~pidpbc_pin.ConfigurationError` naming it."""
    if not (finite_real(value) and cast(float, value) > 0):
        raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r:.40}")
    return float(cast(float, value))


#: Text members of :meth:`Trajectory.save_npz`, and the value of each a file without it means
#: (the later ones came with later versions).
_NPZ_TEXT = {
    "status": None,
    "message": None,
    "robot_name": None,
    "form": None,
    "plant_name": "",
    "engine": "pinocchio",
}
#: Other members of every file of :meth:`Trajectory.save_npz` (control_period: NaN for None).
_NPZ_META = ("coordinate_names", "setpoint_times", "nfev", "wall_time", "control_period")
_NPZ_REQUIRED = (
    "t",
    "q",
    "v",
    "tau",
    "q_star",
    *(k for k, v in _NPZ_TEXT.items() if v is None),
    *_NPZ_META,
)


def _check_npz_shapes(
    kw: Mapping[str, np.ndarray | None], fail: Callable[[str], Exception]
) -> None:
    """Shapes of a loaded trajectory: t (N,), q, v, qdd, q_star (N, n), the rest (N, ...)."""
    t, q = cast("np.ndarray", kw["t"]), cast("np.ndarray", kw["q"])  # required members
    if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise fail(f"t has shape {t.shape} and q {q.shape}; expected (N,) and (N, n)")
    for name, arr in kw.items():
        if arr is None or name == "t":
            continue
        if arr.dtype.kind not in "fiub" or arr.ndim == 0 or arr.shape[0] != t.shape[0]:
            raise fail(
                f"member {name!r} has shape {arr.shape} and dtype {arr.dtype}; "
                f"expected {t.shape[0]} rows of numbers"
            )
        if name in ("v", "qdd", "q_star") and arr.shape != q.shape:
            raise fail(f"member {name!r} has shape {arr.shape}; expected {q.shape}")
