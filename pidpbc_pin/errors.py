"""Exceptions (and warnings) raised by pidpbc_pin, all in this module.

Every error the library raises derives from :class:`PidPbcError`, and also from the built-in
type that fits, so callers can catch either:

- ``ValueError`` for bad input: every class here except the three below
  (:class:`URDFFileNotFound` is a ``FileNotFoundError`` too);
- ``RuntimeError`` for :class:`SimulationError` (a run that cannot be started or continued)
  and :class:`BatchError` (a batch of runs that stopped before its end);
- ``ImportError`` for :class:`MeshcatUnavailable`, :class:`ControlUnavailable` and
  :class:`ExtraUnavailable` (an optional package that is not installed).

The one exception of the family that is not a :class:`PidPbcError` is
:class:`BatchInterrupted`, a ``KeyboardInterrupt``: Ctrl-C during a batch must still stop a
program whose ``except Exception`` would catch an error.

Every warning derives from :class:`PidPbcWarning`, a ``UserWarning``. Subclasses carry
structured fields and build their own message. The modules that raise them re-export them
(``pidpbc_pin.viz.meshcat.MeshcatUnavailable`` is ``pidpbc_pin.errors.MeshcatUnavailable``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

__all__ = [
    "ActuationError",
    "BatchError",
    "BatchInterrupted",
    "ConfigurationError",
    "ControlUnavailable",
    "EquilibriumError",
    "ExtraUnavailable",
    "FrameBudgetWarning",
    "GainError",
    "GainWarning",
    "IdaPbcError",
    "InertiaWarning",
    "JointLimitWarning",
    "MeshNotFoundWarning",
    "MeshRefusedWarning",
    "MeshWarning",
    "MeshcatUnavailable",
    "ModelParameterError",
    "NotInClassError",
    "NotSelfContained",
    "PidPbcError",
    "PidPbcWarning",
    "SimulationError",
    "TrajectoryFileError",
    "URDFError",
    "URDFFileNotFound",
    "UnknownModelError",
    "UnstabilisableError",
    "UsageError",
]


class PidPbcError(Exception):
    """Base class of every error raised by pidpbc_pin."""


class PidPbcWarning(UserWarning):
    """Base class of every warning issued by pidpbc_pin."""


class URDFError(PidPbcError, ValueError):
    """The robot description cannot be loaded or is outside what the library handles.

    Attributes:
        source: file path or a short description of the XML string.
        reason: what is wrong.
        joint: offending joint name, if any.
        link: offending link name, if any.
    """

    def __init__(
        self,
        reason: str,
        source: str | None = None,
        joint: str | None = None,
        link: str | None = None,
    ) -> None:
        self.reason = reason
        self.source = source
        self.joint = joint
        self.link = link
        where = f" ({source})" if source else ""
        super().__init__(f"{reason}{where}")


class URDFFileNotFound(URDFError, FileNotFoundError):
    """The URDF path does not exist."""

    def __init__(self, path: str) -> None:
        URDFError.__init__(self, f"URDF file not found: {path!r}", source=None)
        self.path = path


class ActuationError(PidPbcError, ValueError):
    """The set of actuated joints is invalid.

    Attributes:
        reason: what is wrong.
        valid_joints: names of the joints that can be actuated.
    """

    def __init__(self, reason: str, valid_joints: Sequence[str] = ()) -> None:
        self.reason = reason
        self.valid_joints = tuple(valid_joints)
        msg = reason
        if self.valid_joints:
            msg += "; valid joints are: " + ", ".join(repr(j) for j in self.valid_joints)
        super().__init__(msg)


class ConfigurationError(PidPbcError, ValueError):
    """A configuration or velocity vector has the wrong shape or non-finite entries."""


class NotInClassError(PidPbcError, ValueError):
    """The robot fails an assumption that the requested operation needs.

    Attributes:
        assumption: label of the failed assumption ("A2", "A8", ...).
        residual: relative residual measured.
        tolerance: tolerance it was compared with.
        worst_q: configuration where the residual is largest (``None`` if structural).
    """

    def __init__(
        self,
        assumption: str,
        residual: float,
        tolerance: float,
        worst_q: Iterable[float] | None = None,
        detail: str = "",
    ) -> None:
        self.assumption = assumption
        self.residual = float(residual)
        self.tolerance = float(tolerance)
        self.worst_q = None if worst_q is None else np.asarray(worst_q, dtype=float)
        msg = (
            f"assumption {assumption} fails: residual {self.residual:.3g} > tolerance "
            f"{self.tolerance:.3g}"
        )
        if self.worst_q is not None:
            msg += " at q = " + np.array2string(self.worst_q, precision=4, separator=", ")
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class GainError(PidPbcError, ValueError):
    """Controller gains are invalid or make the control law singular."""


def full_precision(x: Iterable[float]) -> str:
    """``[a, b, ...]`` with each number's ``repr``: ``float(text) == x`` for every entry, so a
    printed vector can be passed back exactly."""
    return "[" + ", ".join(repr(float(v)) for v in np.asarray(x, dtype=float).reshape(-1)) + "]"


class EquilibriumError(PidPbcError, ValueError):
    """The requested equilibrium is not assignable (Prop. 2: grad V_u(q_u*) must vanish).

    The nearest assignable equilibrium is printed with full precision (each number's
    ``repr``), so that copying it from the message back into the call is accepted.

    Attributes:
        residual: |grad V_u(q_u*)| [N or N m].
        tolerance: tolerance it was compared with [N or N m].
        nearest: nearest assignable q_u* found (s,), or ``None``.
        nearest_q_star: the full assignable q* = (nearest, q_a*) (n,), or ``None``.
    """

    def __init__(
        self,
        reason: str,
        residual: float | None = None,
        tolerance: float | None = None,
        nearest: Iterable[float] | None = None,
        q_a: Iterable[float] | None = None,
    ) -> None:
        self.reason = reason
        self.residual = residual
        self.tolerance = tolerance
        self.nearest = None if nearest is None else np.asarray(nearest, dtype=float)
        self.nearest_q_star = None
        msg = reason
        if residual is not None:
            msg += f": |grad V_u(q_u*)| = {residual:.3g}"
            if tolerance is not None:
                msg += f" > tolerance {tolerance:.3g}"
        if self.nearest is not None:
            msg += "; nearest assignable q_u* = " + full_precision(self.nearest)
            if q_a is not None:
                self.nearest_q_star = np.concatenate([self.nearest, np.asarray(q_a, float)])
                msg += f", i.e. q* = {full_precision(self.nearest_q_star)}"
        super().__init__(msg)


class SimulationError(PidPbcError, RuntimeError):
    """A closed-loop simulation cannot be started or run."""


class InertiaWarning(PidPbcWarning):
    """A moving link's inertia tensor is not that of a rigid body (a negative or indefinite
    tensor, moments that break the triangle inequality, inertia without mass), loaded
    because the caller asked (``Robot.from_urdf(..., inertia_check="warn")``)."""


def _partial(partial: object) -> tuple[object, np.ndarray, str]:
    """``partial``, the indices of its missing runs and ``"k of N runs done"`` (a batch's)."""
    missing = np.asarray(getattr(partial, "missing", ()), dtype=np.int64)
    total = len(partial) if hasattr(partial, "__len__") else 0
    return partial, missing, f"{total - missing.size} of {total} runs done"


class BatchError(SimulationError):
    """A batch of runs (``simulate_many``) stopped before every run had come back: a worker
    process died, the Dask cluster failed, or anything else went wrong outside the runs
    themselves (a run that raises only fails its own row).

    Attributes:
        partial: the ``BatchResult`` of the whole batch, in input order: the rows that came
            back, and the others marked (status ``"missing"``, NaN values, the reason in their
            message).
        missing: indices (k,) of the runs without a result (``partial.missing``).
        reason: what stopped the batch (``"TypeName: message"`` of the cause).
    """

    def __init__(self, partial: object, reason: str) -> None:
        self.partial, self.missing, done = _partial(partial)
        self.reason = reason
        super().__init__(
            f"the batch stopped with {done} ({reason}); the finished rows are in .partial, the "
            f"{self.missing.size} missing ones in .missing (simulate_many(..., on_error='keep') "
            "returns them instead)"
        )

    def __reduce__(self) -> tuple[type, tuple[object, str]]:
        return type(self), (self.partial, self.reason)


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) on the process that drives a batch (``simulate_many``): the workers
    are stopped, and the rows finished before travel with the interrupt.

    A ``KeyboardInterrupt``, not a :class:`PidPbcError`: it stops a program the way Ctrl-C
    does, even through ``except Exception``; catch it by name (or as ``KeyboardInterrupt``)
    to keep the rows.

    Attributes:
        partial: the ``BatchResult`` of the whole batch, in input order, the runs without a
            result marked (status ``"missing"``).
        missing: indices (k,) of the runs without a result.
    """

    def __init__(self, partial: object) -> None:
        self.partial, self.missing, done = _partial(partial)
        super().__init__(
            f"the batch was interrupted with {done}; the finished rows are in .partial"
        )

    def __reduce__(self) -> tuple[type, tuple[object]]:
        return type(self), (self.partial,)


class MeshNotFoundWarning(PidPbcWarning):
    """A visual mesh file could not be found or loaded; a primitive shape is drawn instead
    (a box with the link's principal moments of inertia, or a sphere)."""


class MeshRefusedWarning(MeshNotFoundWarning):
    """A mesh of the URDF, or a file a mesh names (a COLLADA image, an OBJ material, a
    texture map), is not read: it lies outside the URDF's folder and the package
    directories (a symlink leading out counts as outside), is not a regular file, is larger
    than ``max_mesh_bytes``, is not an image (for a texture), or is named by a URL scheme
    other than ``file://``. A refused mesh is drawn as a primitive, a refused texture or
    material is left out (see :mod:`pidpbc_pin._meshes`).

    Attributes:
        kind: ``"mesh"``, ``"texture"`` or ``"material"``.
        file: the file name as written in the URDF or the mesh.
        owner: what names it (``"link 'pole'"``, ``"mesh 'm.dae' (link 'pole')"``).
        reason: why it is refused.
        instead: what is drawn instead.
        source: the URDF.
    """

    def __init__(
        self, kind: str, file: str, owner: str, reason: str, instead: str, source: str = ""
    ) -> None:
        self.kind = kind
        self.file = file
        self.owner = owner
        self.reason = reason
        self.instead = instead
        self.source = source
        where = f" ({source})" if source else ""
        super().__init__(f"{kind} {file!r} of {owner} refused: {reason}; {instead}{where}")


class TrajectoryFileError(ConfigurationError):
    """A file given to ``Trajectory.load_npz`` is missing, truncated, or not a trajectory.

    Attributes:
        path: the file.
        reason: what is wrong with it.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"cannot read a trajectory from {path!r}: {reason}")


# ---------------------------------------------------------------------------- loading
class UnknownModelError(URDFError):
    """No bundled model has this name (:func:`pidpbc_pin.load_model`).

    Attributes:
        name: the name asked for.
        valid_names: names of the bundled models.
    """

    def __init__(self, name: str, valid_names: Sequence[str]) -> None:
        self.name = name
        self.valid_names = tuple(valid_names)
        super().__init__(
            f"unknown bundled model {name!r}; bundled models are: "
            + ", ".join(repr(n) for n in self.valid_names)
        )


class ModelParameterError(PidPbcError, ValueError):
    """A parameter of a bundled model is unknown or has an invalid value.

    Attributes:
        model: model name.
        parameter: offending parameter name.
        valid_parameters: names the model accepts.
    """

    def __init__(
        self, model: str, parameter: str, reason: str, valid_parameters: Sequence[str]
    ) -> None:
        self.model = model
        self.parameter = parameter
        self.valid_parameters = tuple(valid_parameters)
        super().__init__(
            f"model {model!r}, parameter {parameter!r}: {reason}; parameters of {model!r} "
            "are: " + ", ".join(self.valid_parameters)
        )


# ---------------------------------------------------------------------------- analysis
class UnstabilisableError(GainError):
    """No linear feedback stabilises the linearisation: a mode with Re >= 0 is unreachable
    from the inputs (PBH test), or Q leaves a mode on the imaginary axis unweighted.

    Attributes:
        eigenvalue: the eigenvalue [1/s] of the offending mode.
        states: the states that mode involves most.
    """

    def __init__(self, reason: str, eigenvalue: complex, states: tuple[str, ...]) -> None:
        self.eigenvalue = complex(eigenvalue)
        self.states = tuple(states)
        super().__init__(reason)


def _install_hint(
    feature: str, what: str, extra: str, package: str, cause: BaseException | None
) -> str:
    """``"<feature> needs <what>: pip install ..."``, and why the import failed if known."""
    failed = "" if cause is None else f" (import failed: {cause})"
    return (
        f"{feature} needs {what}: pip install 'pidpbc_pin[{extra}]' (or pip install {package})"
        + failed
    )


class ControlUnavailable(PidPbcError, ImportError):
    """python-control cannot be imported (needed by ``Linearization.to_statespace`` and the
    ``to_iosystem`` bridges of :mod:`pidpbc_pin.analysis.iosys`).

    Attributes:
        feature: what needed it, e.g. ``"to_statespace()"``.
    """

    def __init__(
        self, cause: BaseException | None = None, feature: str = "to_statespace()"
    ) -> None:
        self.feature = feature
        hint = _install_hint(feature, "python-control", "control", "control", cause)
        super().__init__(hint, name="control")


class ExtraUnavailable(PidPbcError, ImportError):
    """An optional package of an extra of pidpbc_pin cannot be imported, e.g. pandas for
    ``Trajectory.to_pandas()`` (extra ``pidpbc_pin[pandas]``) or xarray for
    ``Trajectory.to_xarray()`` (extra ``pidpbc_pin[xarray]``).

    Attributes:
        package: the module that failed to import, e.g. ``"pandas"``.
        extra: the extra of pidpbc_pin that installs it.
        feature: what needed it, e.g. ``"Trajectory.to_pandas()"``.
    """

    def __init__(
        self, package: str, extra: str, feature: str, cause: BaseException | None = None
    ) -> None:
        self.package, self.extra, self.feature = package, extra, feature
        super().__init__(_install_hint(feature, package, extra, package, cause), name=package)


# ---------------------------------------------------------------------------- viz, MuJoCo, CLI
class MeshcatUnavailable(PidPbcError, ImportError):
    """meshcat (or Pinocchio's MeshCat visualiser) cannot be imported."""

    def __init__(self, cause: BaseException | None = None) -> None:
        failed = "" if cause is None else f" (import failed: {cause})"
        super().__init__(f"3-D playback needs the 'meshcat' package: pip install meshcat{failed}")


class NotSelfContained(PidPbcError, ValueError):
    """A generated HTML page would fetch something from outside the file.

    Attributes:
        urls: the external references found.
    """

    def __init__(self, urls: Sequence[str]) -> None:
        self.urls = tuple(urls)
        shown = ", ".join(repr(u) for u in self.urls[:5])
        more = f" and {len(self.urls) - 5} more" if len(self.urls) > 5 else ""
        super().__init__(
            f"the HTML animation is not self-contained: it references {shown}{more}; "
            "only data: URIs are allowed"
        )


class FrameBudgetWarning(PidPbcWarning):
    """An HTML animation plays faster than asked: the motion needed more keyframes than
    the page's frame budget (``save_html(..., max_frames=...)``); the page says so too."""


class GainWarning(PidPbcWarning):
    """Gains of ``PIDPBC(...)`` that do not stabilise q*: A5 or A7 fails at q*, or the
    linearised closed loop has a pole in the right half plane (checked at q* only, on
    construction; :meth:`PIDPBC.check_gains` checks a domain).

    Attributes:
        assumptions: the conditions that fail at q* (``"A5"``, ``"A7"``), in order.
        reasons: what was found, one sentence each (values at q*).
        pole: the rightmost pole [1/s] when it lies in the right half plane, else ``None``.
        controller: description of the controller.
    """

    def __init__(
        self,
        assumptions: Sequence[str],
        reasons: Sequence[str],
        pole: complex | None,
        controller: str = "PIDPBC",
    ) -> None:
        self.assumptions = tuple(dict.fromkeys(assumptions))
        self.reasons = tuple(reasons)
        self.pole = pole
        self.controller = controller
        parts = []
        if self.assumptions:
            fails = " and ".join(self.assumptions)
            parts.append(f"the gains fail {fails} at q* ({'; '.join(self.reasons)})")
        if pole is not None:
            parts.append(
                f"the linearised closed loop has a pole at {_pole_text(pole)} in the right "
                "half plane (unstable)"
            )
        super().__init__(
            f"{controller}: " + "; ".join(parts) + ": q* is not stabilised by these gains. "
            "Change the gains (pp.tune_gains finds gains meeting A5 and A7; "
            "ctrl.check_gains() and ctrl.poles() say more)"
        )


def _pole_text(pole: complex) -> str:
    """A pole as the warnings print it: ``+22.8 1/s`` or ``+1.5 +- 3.2j 1/s``."""
    if abs(pole.imag) <= 1e-12 * max(1.0, abs(pole)):
        return f"{pole.real:+.3g} 1/s"
    return f"{pole.real:+.3g} +- {abs(pole.imag):.3g}j 1/s"


class JointLimitWarning(PidPbcWarning):
    """An initial state or set point outside the URDF joint limits, simulated because the
    caller asked (``simulate(..., physics=Physics(joint_limits="warn"))``)."""


class MeshWarning(PidPbcWarning):
    """A visual or collision mesh of the URDF could not be given to MuJoCo and was dropped."""


class UsageError(PidPbcError, ValueError):
    """Bad command-line arguments of the ``pidpbc`` command (exit status 2)."""


class IdaPbcError(PidPbcError, ValueError):
    """An IDA-PBC design (:class:`~pidpbc_pin.IDAPBC`) that does not exist or is not defined
    here: the robot outside the setting of :func:`~pidpbc_pin.check_idapbc` (underactuation
    degree one, M on one coordinate), a condition of the design failing (M_d not positive
    definite, V_d without a strict minimum at q*, the matching ODEs singular), or a state
    outside the interval of q_r on which the matching ODEs were solved.

    Attributes:
        condition: the name of the failing condition (as in the report of
            :func:`~pidpbc_pin.check_idapbc`, e.g. ``"degree one"``, ``"domain"``).
        reason: what fails, by how much and where.
        run_status: the status of a simulated run this error ends (``"left_domain"`` for
            the ``"domain"`` condition, None otherwise).
    """

    def __init__(self, condition: str, reason: str) -> None:
        self.condition = condition
        self.reason = reason
        self.run_status = "left_domain" if condition == "domain" else None
        super().__init__(f"IDA-PBC condition {condition!r} fails: {reason}")
