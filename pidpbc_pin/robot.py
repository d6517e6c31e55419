"""The robot: a Pinocchio model, which joints are actuated, and the paper's coordinates.

A :class:`Robot` wraps a ``pinocchio.Model`` built from a URDF and exposes the quantities of
Romero, Donaire, Ortega (2018) in the paper's coordinate order ``q = (q_u, q_a)``: the
unactuated coordinates first, in the URDF tree's joint order, then the actuated ones in the
order the user listed them (``actuated=[...]``; tree order when they are read from the
URDF's ``<transmission>`` elements). Every coordinate is one joint angle [rad] or
displacement [m]: continuous joints, which Pinocchio represents by ``(cos, sin)``, are
handled in minimal coordinates and mapped to Pinocchio configurations with
``pin.integrate`` from ``pin.neutral``.

Dynamics (eq. (1) [lagr] of the paper):

.. math::

    M(q) \\ddot q + C(q, \\dot q) \\dot q + \\nabla V(q) = G \\tau,
    \\qquad G = \\begin{bmatrix} 0_{s \\times m} \\\\ I_m \\end{bmatrix}.

M comes from ``pin.crba``, C from ``pin.computeCoriolisMatrix`` (Christoffel symbols of the
first kind, so that :math:`\\dot M = C + C^\\top`), the gravity part of :math:`\\nabla V` from
``pin.computeGeneralizedGravity`` and forward dynamics from ``pin.aba``. Joint springs, which
URDF cannot describe, are added through the ``springs`` argument.

Pinocchio ignores URDF ``<dynamics damping friction>`` in ``aba``; so do the model's
methods. The simulation engine applies the plant's damping explicitly
(:attr:`Robot.damping_coefficients`).

The constructors' work (reading and checking the URDF, the joint kinds, the actuation, the
visual geometry, the load-time checks) is done by functions of :mod:`pidpbc_pin._loading`;
this module holds the robot's quantities.
"""

from __future__ import annotations

import functools
import math
import os
import types
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeAlias, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from . import _loading, _mapped, _meshes, _urdf, validation
from ._lazy import lazy_type
from ._loading import MASS_MATRIX_RTOL, PINOCCHIO_NO_LIMIT, joint_ids
from ._urdf import INERTIA_RTOL
from .errors import ActuationError, ConfigurationError, ControlUnavailable
from .protocols import FloatArray, IntArray

if TYPE_CHECKING:
    from control import NonlinearIOSystem
else:
    NonlinearIOSystem = lazy_type("control", "NonlinearIOSystem")

__all__ = [
    "COUPLING_EPSABS",
    "COUPLING_EPSREL",
    "DEFAULT_PRISMATIC_SPAN",
    "DynamicTerms",
    "GRADIENT_SCALE_FLOOR",
    "GRADIENT_SCALE_SAMPLES",
    "INERTIA_RTOL",
    "MASS_MATRIX_RTOL",
    "NO_LIMIT",
    "PINOCCHIO_NO_LIMIT",
    "Robot",
    "SCALE_FLOOR",
    "Spring",
    "SpringSpec",
    "joint_ids",
    "symmetrize_upper",
]

#: Half-width [m] of the default sampling box of a prismatic joint without finite limits.
DEFAULT_PRISMATIC_SPAN = 1.0

#: Position limits larger than this in absolute value [rad] or [m] are treated as "no limit"
#: (URDF exporters write 1e16, 3.4e38 or 1e30 for an unlimited joint).
NO_LIMIT = 1e3

#: Absolute [rad or m] and relative tolerances of the quadrature of V_N
#: (:meth:`Robot.coupling_potential`).
COUPLING_EPSABS = 1e-13
COUPLING_EPSREL = 1e-12

#: Gauss-Legendre node counts of the two quadratures of V_N compared before falling back
#: to adaptive quadrature.
COUPLING_NODES = (12, 24)

#: Number of seeded samples of the default domain behind :meth:`Robot.gradient_scale`.
GRADIENT_SCALE_SAMPLES = 16

#: Floor [N m or N] of :meth:`Robot.gradient_scale` (a robot without gravity or springs).
GRADIENT_SCALE_FLOOR = 1e-12

#: Floor of a scale that a residual is divided by, so that an all-zero quantity gives 0/floor
#: instead of 0/0.
SCALE_FLOOR = 1e-300


def symmetrize_upper(upper: ArrayLike) -> FloatArray:
    """The symmetric matrix whose upper triangle ``upper`` holds (the last two axes).

    ``pin.crba`` and ``pin.computeMinverse`` fill only the upper triangle of M and
    :math:`M^{-1}`; this mirrors it: :math:`S = \\mathrm{triu}(U) + \\mathrm{triu}(U, 1)^\\top`.
    Works on one matrix (n, n) or a stack (N, n, n).
    """
    up = np.asarray(upper)
    return np.triu(up) + np.swapaxes(np.triu(up, 1), -1, -2)


@dataclass(frozen=True)
class DynamicTerms:
    """M(q), C(q, v) and grad V(q) at one state, in the paper's order q = (q_u, q_a).

    From one ``pin.crba`` (symmetrised), one ``pin.computeCoriolisMatrix`` and one
    ``pin.computeGeneralizedGravity`` (plus the springs): see :meth:`Robot.terms`.

    Attributes:
        M: inertia matrix (n, n) [kg, kg m, kg m^2].
        C: Coriolis matrix (n, n), Christoffel-based, so that dM/dt = C + C^T.
        grad_V: gradient of the potential (n,) [N] or [N m].
        s: number of unactuated coordinates (the split of the blocks).
    """

    M: FloatArray
    C: FloatArray
    grad_V: FloatArray
    s: int

    @property
    def coupling(self) -> FloatArray:
        """:math:`m_{aa}^{-1} m_{au}`, (m, s) (eq. (5) [outlag])."""
        s = self.s
        return cast("FloatArray", np.linalg.solve(self.M[s:, s:], self.M[s:, :s]))


@dataclass(frozen=True)
class Spring:
    """A linear joint spring, :math:`V_k = \\tfrac12 k (q_i - q_{i,0})^2`.

    Attributes:
        stiffness: k [N/m] for a prismatic joint, [N m/rad] for a revolute one.
        rest: rest position :math:`q_{i,0}` [m] or [rad].
    """

    stiffness: float
    rest: float = 0.0


#: What ``springs={joint: spec}`` accepts for one joint: a stiffness k [N/m or N m/rad], a
#: pair (k, rest) (or (k,)) or a :class:`Spring`.
SpringSpec: TypeAlias = float | Sequence[float] | FloatArray | Spring


@functools.cache
def _gauss_legendre_01(k: int) -> tuple[tuple[float, float], ...]:
    # computed on first use: numpy.polynomial costs tens of ms to import
    x, w = np.polynomial.legendre.leggauss(k)
    return tuple(zip((0.5 * (x + 1.0)).tolist(), (0.5 * w).tolist(), strict=False))


def _gauss_legendre_coupling(
    robot: Robot, q_u: FloatArray, epsabs: float, epsrel: float
) -> tuple[FloatArray, np.ndarray]:
    """V_N at N points q_u (N, s) by the two Gauss-Legendre rules of :data:`COUPLING_NODES`
    (read at the call), and whether each point's two values agree to
    ``epsabs + epsrel |V_N|``: (V_N (N, m) by the finer rule, agreement (N,)).

    :math:`V_N(q_u) = \\int_0^1 m_{aa}^{-1} m_{au}(t q_u)\\, q_u\\, dt` with m_aa at q = 0,
    the ``pin.crba`` calls of every node of every point in one loop (:mod:`pidpbc_pin._mapped`)
    and the sums vectorised over the points; each rule's sum runs over its nodes in order,
    :math:`((w_0 f_0 + w_1 f_1) + w_2 f_2) + \\dots` (``np.add.accumulate``, sequential by
    definition). The one quadrature rule behind :meth:`Robot.coupling_potential` and the
    batched signals (:func:`pidpbc_pin._diagnostics.coupling_potentials`).
    """
    s, n, m = robot.s, robot.n, robot.m
    rules = [np.array(_gauss_legendre_01(k)).T for k in COUPLING_NODES]  # (t, w) each
    ts = np.concatenate([t for t, _ in rules])
    nodes = np.multiply.outer(ts, q_u).reshape(-1, s)  # t q_u, node-major
    Q = np.zeros((len(nodes) + 1, n))  # the nodes, then q = 0 for m_aa
    Q[:-1, :s] = nodes
    rows = list(robot.configurations(Q))
    Ms = _mapped.stack(_mapped.crba_calls(robot.model, robot.data, rows), (len(Q), n, n))
    pu, pa = robot.velocity_index[:s], robot.velocity_index[s:]
    m_aa = symmetrize_upper(Ms[-1])[np.ix_(pa, pa)]  # M(0)'s, as Robot.mass_matrix has it
    # m_au (m, s) from crba's upper triangle, where entry (a, u) sits at (min, max)
    au = (np.minimum.outer(pa, pu), np.maximum.outer(pa, pu))
    blocks = Ms[:-1, au[0], au[1]].reshape(ts.size, len(q_u), m, s)
    f = np.einsum("knij,nj->kni", blocks, q_u)  # m_au(t q_u) q_u at every node
    coarse, fine = (  # each rule's sum of w_j f_j over its own nodes
        np.linalg.solve(m_aa, np.add.accumulate(w[:, None, None] * f_k, axis=0)[-1].T).T
        for (_, w), f_k in zip(rules, np.split(f, [len(rules[0][0])]), strict=True)
    )
    return fine, (np.abs(fine - coarse) <= epsabs + epsrel * np.abs(fine)).all(1)


def _check_spring(jname: str, spec: object) -> Spring:
    """A :class:`Spring` from k, (k,), (k, rest) or a Spring, each number real and finite."""
    if isinstance(spec, Spring):
        parts: tuple[object, ...] = (spec.stiffness, spec.rest)
    else:
        parts = tuple(spec) if isinstance(spec, (tuple, list, np.ndarray)) else (spec,)
    if 1 <= len(parts) <= 2 and all(validation.finite_real(x) for x in parts):
        return Spring(*(float(cast(float, x)) for x in parts))
    raise ConfigurationError(
        f"springs[{jname!r}] must be a finite stiffness k [N/m or N m/rad] or a pair "
        f"(k, rest), got {spec!r:.80}"
    )


class Robot:
    """An underactuated robot in the coordinates of Romero et al. 2018.

    Build one with :meth:`from_urdf`, :meth:`from_example_robot_data` or
    :func:`pidpbc_pin.load_model`, or from Pinocchio objects with :meth:`from_model` and
    :meth:`from_robot_wrapper`. All arrays are ``float64`` and in the order
    ``q = (q_u, q_a)`` given by :attr:`coordinate_names`: q_u in the tree's joint order, q_a
    in the order of the ``actuated`` list (swapping two names swaps the two entries of q_a
    and the rows and columns of M, grad V and the controller's torque with them).

    The object holds one ``pinocchio.Data`` that its methods reuse: it is not thread-safe.

    Attributes:
        model: the robot's own copy of the ``pinocchio.Model`` it was given (the caller's
            model is never changed; do not modify this one).
        n: number of degrees of freedom.
        s: number of unactuated coordinates.
        m: number of actuated coordinates.
        coordinate_names: joint name of each entry of q.
        actuated_joints / unactuated_joints: joint names of q_a (in the order given) / q_u
            (tree order).
        load_notes: what loading changed or reported (a default XML namespace removed, an
            undeclared ``world`` link added, Pinocchio's warnings...).
        gravity: gravity vector [m/s^2] in the world frame (read-only).
        urdf_xml: the URDF text the robot was built from, as read (decoded, before the
            changes listed in ``load_notes``); ``None`` for :meth:`from_model`.
        package_dirs: directories that resolve ``package://`` mesh URIs (visuals only):
            those given, then the URDF file's own directory.
        max_mesh_bytes: largest mesh, material or texture file read for this robot
            [bytes] (visuals and MuJoCo's geometry alike); checked with ``stat`` before a
            file is opened.
        springs: joint springs, name -> frozen :class:`Spring`, a read-only mapping fixed at
            construction (``Robot.from_urdf(..., springs=...)`` builds one with others).
        name: robot name.
        velocity_index: Pinocchio velocity index of each coordinate, (n,) read-only: entry
            i of q in the paper's order is entry ``velocity_index[i]`` of Pinocchio's
            tangent vector.
        tangent_index: the inverse permutation of ``velocity_index`` (``x[tangent_index]`` is
            x in Pinocchio's order), or ``None`` when both orders are the same.
        has_continuous_joints: True when some joint is continuous, so that Pinocchio's
            configuration (nq) is not the coordinates (nv) and :meth:`configuration` calls
            ``pin.integrate``.
        has_springs: True when some joint spring has a nonzero stiffness.
        spring_stiffness: stiffness k of each coordinate's spring, (n,) read-only [N/m] or
            [N m/rad].
        spring_rest: rest position of each coordinate's spring, (n,) read-only [m] or [rad].
    """

    def __init__(
        self,
        model: pin.Model,
        actuated: Sequence[str],
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, SpringSpec] | None = None,
        urdf_xml: str | None = None,
        package_dirs: Sequence[str] = (),
        name: str | None = None,
        source: str | None = None,
        visual_model: pin.GeometryModel | None = None,
        load_notes: Sequence[str] = (),
        max_mesh_bytes: int | None = None,
    ) -> None:
        _loading.check_models(model, visual_model)
        # the robot owns its copy: setting gravity never changes the caller's model
        model = pin.Model(model)
        self.model = model
        self.name = _loading.optional_text("name", name) or model.name
        self.source = _loading.optional_text("source", source)
        self.urdf_xml = _loading.optional_text("urdf_xml", urdf_xml)
        self.package_dirs = _loading.texts("package_dirs", package_dirs, paths=True)
        self._visual_model: pin.GeometryModel | None = visual_model
        self.max_mesh_bytes = _loading.mesh_cap(max_mesh_bytes)
        self._mesh_folder: _meshes.MeshFolder | None = None
        #: What loading changed or reported (namespace removed, world link added,
        #: Pinocchio's messages...), in order.
        self.load_notes: tuple[str, ...] = _loading.texts("load_notes", load_notes)

        kind_of = _loading.movable_joints(model, self.source)
        self.joint_names: tuple[str, ...] = tuple(kind_of)
        # q_u: the unactuated joints in tree order; q_a: the actuated ones in the order given
        self.actuated_joints, self.unactuated_joints = _loading.actuation(
            self.joint_names, actuated
        )
        self.coordinate_names = self.unactuated_joints + self.actuated_joints
        self.n = len(self.coordinate_names)
        self.m = len(self.actuated_joints)
        self.s = self.n - self.m

        # idx[i] = Pinocchio velocity index of our coordinate i.
        self._joint_id = joint_ids(model)
        idx = [model.joints[self._joint_id[c]].idx_v for c in self.coordinate_names]
        self.velocity_index: IntArray = _read_only(np.array(idx))
        self._identity_order = bool(np.all(self.velocity_index == np.arange(self.n)))
        self._inv_idx = _read_only(np.argsort(self.velocity_index))
        self.tangent_index: IntArray | None = None if self._identity_order else self._inv_idx
        self.joint_kinds = tuple(kind_of[c] for c in self.coordinate_names)
        self.has_continuous_joints = model.nq != model.nv
        self._neutral = pin.neutral(model)
        self._zero_force = _read_only(np.zeros(self.n))

        if gravity is not None:
            model.gravity = pin.Motion(np.concatenate([_loading.gravity(gravity), np.zeros(3)]))
        self.gravity = _read_only(np.array(model.gravity.linear, dtype=float))
        self._set_springs(springs)

        self.data = model.createData()
        self._model0 = pin.Model(model)
        self._model0.gravity = pin.Motion.Zero()
        self._data0 = self._model0.createData()
        _loading.check_mass_matrix(
            self.mass_matrix, self.default_domain(), self.coordinate_names, model, self.source
        )

    def _set_springs(self, springs: Mapping[str, SpringSpec] | None) -> None:
        if springs is not None and not isinstance(springs, Mapping):
            raise ConfigurationError(
                f"springs must be a mapping {{joint: k or (k, rest)}}, got "
                f"{type(springs).__name__}: {springs!r:.80}"
            )
        given: dict[str, Spring] = {}
        for jname, spec in dict(springs or {}).items():
            if not isinstance(jname, str) or jname not in self.coordinate_names:
                raise ActuationError(f"spring on unknown joint {jname!r}", self.joint_names)
            given[jname] = _check_spring(jname, spec)
        each = [given.get(c, Spring(0.0)) for c in self.coordinate_names]
        k, rest = (np.array([getattr(sp, f) for sp in each]) for f in ("stiffness", "rest"))
        #: Joint springs, joint name -> frozen :class:`Spring`: a read-only mapping fixed at
        #: construction (the dynamics use the stiffness and rest arrays built from it; build
        #: another robot for other springs).
        self.springs: Mapping[str, Spring] = types.MappingProxyType(given)
        self.spring_stiffness, self.spring_rest = _read_only(k), _read_only(rest)
        self.has_springs = bool(np.any(k != 0.0))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_urdf(
        cls,
        urdf: str | bytes | os.PathLike[str],
        actuated: Sequence[str] | None = None,
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, SpringSpec] | None = None,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
        name: str | None = None,
        inertia_check: str = "error",
        max_mesh_bytes: int | None = None,
    ) -> Robot:
        """Load a robot from a URDF file path or an XML string.

        Coordinates: q = (q_u, q_a) with q_u the unactuated joints in the URDF tree's order
        and q_a the actuated joints **in the order of** ``actuated`` (in tree order when they
        are read from ``<transmission>`` elements); :attr:`coordinate_names` says which is
        which.

        Files as real users have them load: the text is decoded as its byte-order mark or
        XML declaration says (UTF-8, UTF-16, Latin-1...); a default XML namespace is
        removed; an undeclared parent link ``world`` is added as the fixed world frame; a
        visual mesh that cannot be found is drawn as a primitive (see :attr:`visual_model`);
        a ``<material>`` without a name is given an internal one; a prismatic or revolute
        joint without ``<limit>`` is unbounded; a negative ``effort`` or ``velocity`` is
        taken as undeclared (no limit, ``inf`` in :attr:`effort_limits` /
        :attr:`velocity_limits`). Each such change is listed in :attr:`load_notes`. Every
        inertial and joint is validated first (finite numbers, positive mass for a body with
        inertia, a positive semi-definite inertia satisfying the triangle inequality up to
        :data:`INERTIA_RTOL`, lower <= upper limits, no unexpanded xacro).

        Args:
            urdf: path to a ``.urdf`` file, the XML itself (any string containing ``<``) or
                its bytes.
            actuated: names of the actuated joints, in the order wanted for q_a. When
                ``None``, they are read from the URDF's ``<transmission>`` elements.
            gravity: gravity vector [m/s^2], default ``(0, 0, -9.81)``.
            springs: joint springs ``{joint: k}`` or ``{joint: (k, rest)}``, k in [N/m] or
                [N m/rad].
            package_dirs: directories to resolve ``package://`` mesh URIs (visuals only).
                Meshes and the files they name are read only from these folders and the
                URDF file's own (a URDF given as a string has none: only these), see
                :mod:`pidpbc_pin._meshes`.
            name: robot name (default: the URDF's).
            inertia_check: what a moving link's non-physical inertia tensor (negative or
                indefinite, principal moments breaking the triangle inequality, inertia
                without mass) does: ``"error"`` (default) a :class:`URDFError` naming this
                option; ``"warn"`` an :class:`~pidpbc_pin.errors.InertiaWarning` and a load
                note; ``"off"`` a load note only. For a file known to carry such numbers,
                e.g. a planar model whose unused axes have placeholder moments; the mass
                matrix M(q) is checked for singularity either way.
            max_mesh_bytes: largest mesh, material or texture file read [bytes]
                (default :data:`pidpbc_pin._meshes.MAX_MESH_BYTES`, 64 MiB); a larger one
                is refused before it is opened and drawn as a primitive.

        Raises:
            URDFError: missing or binary file, malformed XML, unexpanded xacro, non-physical
                inertials, bad joint numbers, dangling links, joints outside the class,
                external XML entities, Pinocchio refusing the file (its own messages are in
                the error), or Pinocchio's model differing from the checked document (an
                ``<inertial>`` or joint it could not parse: body inertias and joint
                placements are compared).
            ActuationError: unknown, empty or complete actuated set, or not joint names.
            ConfigurationError: bad ``gravity``, ``springs`` or ``inertia_check``.
        """
        return cls(
            **_loading.urdf_arguments(urdf, actuated, package_dirs, name, inertia_check),
            gravity=gravity,
            springs=springs,
            max_mesh_bytes=max_mesh_bytes,
        )

    @classmethod
    def from_model(
        cls,
        model: pin.Model,
        actuated: Sequence[str],
        visual_model: pin.GeometryModel | None = None,
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, SpringSpec] | None = None,
        name: str | None = None,
    ) -> Robot:
        """A robot from a ``pinocchio.Model`` (copied; the caller's model is not changed).

        Args:
            model: the kinematic tree, one-DOF revolute or prismatic joints only.
            actuated: actuated joint names, in the order wanted for q_a.
            visual_model: its visual ``pinocchio.GeometryModel``; ``None`` draws one
                primitive per body from the inertias (see :attr:`visual_model`).
            gravity, springs, name: as in :meth:`from_urdf` (gravity defaults to the
                model's).

        Raises:
            ConfigurationError: ``model`` or ``visual_model`` of the wrong type.
            URDFError, ActuationError: as :meth:`from_urdf`.
        """
        _loading.check_models(model, visual_model)
        return cls(
            model,
            actuated,
            gravity=gravity,
            springs=springs,
            name=name,
            source=f"pinocchio.Model {model.name!r}",
            visual_model=visual_model,
        )

    @classmethod
    def from_robot_wrapper(
        cls,
        wrapper: object,
        actuated: Sequence[str],
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, SpringSpec] | None = None,
        name: str | None = None,
    ) -> Robot:
        """A robot from a ``pinocchio.RobotWrapper`` (its model and visual model).

        Raises:
            ConfigurationError: ``wrapper`` has no ``model`` of type ``pinocchio.Model``.
        """
        model, visual = _loading.wrapper_models(wrapper)
        return cls.from_model(model, actuated, visual, gravity=gravity, springs=springs, name=name)

    @classmethod
    def from_example_robot_data(
        cls,
        name: str,
        actuated: Sequence[str] | None = None,
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, SpringSpec] | None = None,
        inertia_check: str = "error",
    ) -> Robot:
        """Load a model of the ``example-robot-data`` package by its loader name.

        Only the URDF is read (no meshes are loaded until a visualiser asks for them). A
        model whose loader adds a free-flyer root joint is reported as outside the class.
        ``inertia_check`` as in :meth:`from_urdf`.

        Raises:
            URDFError: unknown name, SDF-only model, floating base or other joints outside
                the class.
        """
        path, package_dir = _loading.example_robot_data(name)
        return cls.from_urdf(
            path,
            actuated,
            gravity=gravity,
            springs=springs,
            package_dirs=[package_dir],
            name=name,
            inertia_check=inertia_check,
        )

    # ------------------------------------------------------------------ coordinates
    def check_vector(self, x: object, name: str = "q", size: int | None = None) -> FloatArray:
        """``x`` as a finite float64 vector of ``size`` (default n) entries, or raise.

        The library's one vector check (:func:`pidpbc_pin.validation.state_vector`), with a
        fast path: a float64 array of the right shape and finite entries is returned as it
        is (no copy), so hot loops pay a type test and a dot product.

        Raises:
            ConfigurationError: text, bools, ``None``, a wrong shape or non-finite entries,
                naming ``name``, the value and the coordinates expected.
        """
        size = self.n if size is None else size
        if (
            type(x) is np.ndarray
            and x.dtype == np.float64
            and x.shape == (size,)
            and math.isfinite(x.dot(x))
        ):
            # an overflow of the dot product (|x| > 1e154) only sends x to the full check
            return x
        return validation.state_vector(self, x, name, size)

    def to_tangent(self, x: FloatArray) -> FloatArray:
        """A vector (n,) from the paper's order to Pinocchio's velocity order (no copy when
        the orders agree; no checks: a hot path of the simulation)."""
        return x if self._identity_order else x[self._inv_idx]

    def from_tangent(self, x: FloatArray) -> FloatArray:
        """A vector (n,) from Pinocchio's velocity order to the paper's order (no checks)."""
        return x if self._identity_order else x[self.velocity_index]

    def permute_matrix(self, mat: FloatArray) -> FloatArray:
        """A matrix (n, n), or a stack (N, n, n), from Pinocchio's velocity order to the
        paper's, rows and columns."""
        i = self.velocity_index
        return mat if self._identity_order else mat[..., i, :][..., i]

    def spring_force(self, q: FloatArray) -> FloatArray:
        """:math:`k (q - q_0)`, the springs' part of grad V, (n,) [N] or [N m] (no checks)."""
        return self.spring_stiffness * (q - self.spring_rest)

    def configuration(self, q: ArrayLike) -> FloatArray:
        """Pinocchio configuration vector (size ``model.nq``) of minimal coordinates q.

        Implements :math:`q_{pin} = \\mathrm{integrate}(\\mathrm{neutral}, q)`, so a continuous
        joint's angle becomes ``(cos, sin)``.
        """
        return self.configuration_unchecked(self.check_vector(q))

    def configuration_unchecked(self, q: FloatArray) -> FloatArray:
        """:meth:`configuration` of a finite float64 vector (n,) (not checked: the hot path
        of the controller and the engine, after :meth:`check_vector`)."""
        dq = self.to_tangent(q)
        if not self.has_continuous_joints:
            # the gather of a permuted order is already a fresh array
            return dq if dq is not q else np.array(dq, dtype=float)
        return pin.integrate(self.model, self._neutral, dq)

    def configurations(self, qs: FloatArray) -> FloatArray | list[FloatArray]:
        """:meth:`configuration_unchecked` of every row of ``qs`` (N, n) (no checks): one array
        (N, nq) in Pinocchio's order, or a list of N configurations with continuous joints
        (the stacks of the batched signals and quadratures)."""
        if self.has_continuous_joints:
            return [self.configuration_unchecked(x) for x in qs]
        return qs if self._identity_order else np.ascontiguousarray(qs[:, self._inv_idx])

    def minimal_coordinates(self, q_pin: ArrayLike) -> FloatArray:
        """Inverse of :meth:`configuration`: angles in (-pi, pi] for continuous joints."""
        q_pin = validation.vector("Pinocchio configuration", q_pin, self.model.nq)
        return self.from_tangent(pin.difference(self.model, self._neutral, q_pin))

    def split(self, x: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Split a vector of size n into its (unactuated, actuated) parts."""
        x = np.asarray(x, dtype=float)
        return x[: self.s], x[self.s :]

    def join(self, x_u: ArrayLike, x_a: ArrayLike) -> FloatArray:
        """Concatenate (x_u, x_a) into a vector of size n."""
        x_u = self.check_vector(np.atleast_1d(x_u), "q_u", self.s)
        x_a = self.check_vector(np.atleast_1d(x_a), "q_a", self.m)
        return np.concatenate([x_u, x_a])

    def default_domain(self) -> tuple[FloatArray, FloatArray]:
        """Default sampling box (lower, upper) per coordinate.

        The URDF joint limits; continuous joints and revolute joints without finite limits
        get [-pi, pi]; prismatic joints without finite limits get
        +-:data:`DEFAULT_PRISMATIC_SPAN` [m].
        """
        lo, hi = self.position_limits()
        free = ~np.isfinite(lo)
        span = np.where(np.array(self.joint_kinds) == "prismatic", DEFAULT_PRISMATIC_SPAN, np.pi)
        lo[free], hi[free] = -span[free], span[free]
        return lo, hi

    def position_limits(self) -> tuple[FloatArray, FloatArray]:
        """URDF position limits (lower, upper) per coordinate, (n,) each, [rad] or [m].

        ``(-inf, inf)`` for a continuous joint and for a joint whose limits are not usable:
        non-finite, larger than :data:`NO_LIMIT` in absolute value, or lower >= upper.
        """
        model = self.model
        iq = [model.joints[self._joint_id[c]].idx_q for c in self.coordinate_names]
        low, up = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        # the comparisons are False for NaN
        usable = (np.abs(low) < NO_LIMIT) & (np.abs(up) < NO_LIMIT) & (up > low)
        usable &= np.array(self.joint_kinds) != "continuous"
        return np.where(usable, low, -np.inf), np.where(usable, up, np.inf)

    def gradient_scale(self) -> float:
        """Largest |grad V(q)| over :data:`GRADIENT_SCALE_SAMPLES` seeded samples of the
        default domain [N m or N] (at least :data:`SCALE_FLOOR`): the scale of the relative
        equilibrium tolerance (eq. (25) [nabvu1]). Computed once (gravity and springs are fixed).
        """
        if "_gradient_scale" not in self.__dict__:
            lo, hi = self.default_domain()
            Q = np.random.default_rng(0).uniform(lo, hi, size=(GRADIENT_SCALE_SAMPLES, self.n))
            largest = max(float(np.linalg.norm(self.potential_gradient(q))) for q in Q)
            self.__dict__["_gradient_scale"] = max(largest, GRADIENT_SCALE_FLOOR)
        return float(self.__dict__["_gradient_scale"])

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """Inertia matrix M(q), (n, n), from ``pin.crba`` (eq. (1) [lagr], (3) [Mblocks])."""
        return self._mass_matrix(self.configuration(q))

    def mass_matrices(self, qs: ArrayLike) -> FloatArray:
        """M(q) at every row of ``qs`` (N, n) -> (N, n, n): one ``pin.crba`` a row
        (:mod:`pidpbc_pin._mapped`), the mirror of the upper triangle and the reordering done
        once for the whole stack (the sample banks of the gain and region checks)."""
        qs = np.ascontiguousarray(validation.vector("qs", qs, self.n, ndim=2))
        rows = list(self.configurations(qs))
        U = _mapped.stack(_mapped.crba_calls(self.model, self.data, rows), qs.shape + (self.n,))
        return self.permute_matrix(symmetrize_upper(U))

    def _mass_matrix(self, qp: FloatArray) -> FloatArray:
        return self.permute_matrix(symmetrize_upper(pin.crba(self.model, self.data, qp)))

    def mass_blocks(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Blocks (m_uu, m_au, m_aa) of M(q), eq. (3) [Mblocks]: shapes (s,s), (m,s), (m,m)."""
        M = self.mass_matrix(q)
        s = self.s
        return M[:s, :s], M[s:, :s], M[s:, s:]

    def coriolis_matrix(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """Coriolis matrix C(q, v) from Christoffel symbols (``pin.computeCoriolisMatrix``)."""
        return self._coriolis(self.configuration(q), self.check_vector(v, "v"))

    def _coriolis(self, qp: FloatArray, v: FloatArray) -> FloatArray:
        C = pin.computeCoriolisMatrix(self.model, self.data, qp, self.to_tangent(v))
        return self.permute_matrix(np.array(C))

    def potential_energy(self, q: ArrayLike) -> float:
        """V(q) [J]: gravity (``pin.computePotentialEnergy``) plus joint springs."""
        q = self.check_vector(q)
        qp = self.configuration_unchecked(q)
        V = float(pin.computePotentialEnergy(self.model, self.data, qp))
        if self.has_springs:
            V += 0.5 * float(self.spring_force(q) @ (q - self.spring_rest))
        return V

    def potential_gradient(self, q: ArrayLike) -> FloatArray:
        """grad V(q), (n,) [N] or [N m]: ``pin.computeGeneralizedGravity`` plus springs."""
        q = self.check_vector(q)
        return self._potential_gradient(q, self.configuration_unchecked(q))

    def _potential_gradient(self, q: FloatArray, qp: FloatArray) -> FloatArray:
        g = np.array(self.from_tangent(pin.computeGeneralizedGravity(self.model, self.data, qp)))
        if self.has_springs:
            g += self.spring_force(q)
        return g

    def terms(self, q: ArrayLike, v: ArrayLike) -> DynamicTerms:
        """M(q), C(q, v) and grad V(q) at one state, paper order (:class:`DynamicTerms`).

        One call each of ``pin.crba`` (its upper triangle mirrored by
        :func:`symmetrize_upper`), ``pin.computeCoriolisMatrix`` and
        ``pin.computeGeneralizedGravity``, plus the springs' :math:`k (q - q_0)`: the
        quantities of eq. (1) [lagr] that the controller's law is built from.
        """
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        qp = self.configuration_unchecked(q)
        M = self._mass_matrix(qp)
        return DynamicTerms(M, self._coriolis(qp, v), self._potential_gradient(q, qp), self.s)

    def pinocchio_terms(
        self, q: FloatArray, v: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(M upper, C, g, spring force) as compiled kernels take them (no checks).

        ``pin.crba``'s upper triangle, ``pin.computeCoriolisMatrix`` and
        ``pin.computeGeneralizedGravity`` in **Pinocchio's velocity order** (the kernel
        symmetrises and permutes with :attr:`velocity_index`), and the springs'
        :math:`k (q - q_0)` (n,) in the paper's order (zeros without springs). q and v
        are finite float64 vectors (n,) in the paper's order (see :meth:`check_vector`).
        The arrays are Pinocchio's work buffers: read them before the next call.
        """
        model, data = self.model, self.data
        qp = self.configuration_unchecked(q)
        Mu = pin.crba(model, data, qp)
        C = pin.computeCoriolisMatrix(model, data, qp, self.to_tangent(v))
        gp = pin.computeGeneralizedGravity(model, data, qp)
        spring = self.spring_force(q) if self.has_springs else self._zero_force
        return Mu, C, gp, spring

    def potential_hessian(self, q: ArrayLike) -> FloatArray:
        """Hessian of V(q), (n, n), from ``pin.computeGeneralizedGravityDerivatives``."""
        qp = self.configuration(q)
        H = pin.computeGeneralizedGravityDerivatives(self.model, self.data, qp)
        # np.diag(k) is all zeros without springs
        return self.permute_matrix(np.array(H)) + np.diag(self.spring_stiffness)

    def mass_matrix_derivatives(self, q: ArrayLike) -> FloatArray:
        """dM/dq as an array ``D`` of shape (n, n, n) with ``D[:, :, k] = dM/dq_k``.

        Analytical: column j of M is the RNEA torque at zero velocity and gravity with
        acceleration e_j, so ``pin.computeRNEADerivatives(q, 0, e_j)`` gives d(M e_j)/dq.
        """
        qp = self.configuration(q)
        n = self.n
        D = np.empty((n, n, n))  # Pinocchio's order first, reordered once at the end
        zero = np.zeros(n)
        for j, a in enumerate(np.eye(n)):
            D[:, j, :] = pin.computeRNEADerivatives(self._model0, self._data0, qp, zero, a)[0]
        i = self.velocity_index
        return D if self._identity_order else D[np.ix_(i, i, i)]

    def forward_dynamics(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Accelerations qdd (n,) for actuated forces tau (m,), by ``pin.aba`` (eq. (1) [lagr])."""
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        tau = self.check_vector(np.atleast_1d(tau), "tau", self.m)
        full = np.zeros(self.n)
        full[self.s :] = tau
        return self.generalized_forward_dynamics(q, v, full)

    def generalized_forward_dynamics(
        self, q: FloatArray, v: FloatArray, gen_force: FloatArray
    ) -> FloatArray:
        """qdd (n,) under a generalised force (n,) on every coordinate, paper order, by
        ``pin.aba`` (the springs' force is subtracted here). No checks: the plant's hot
        path; q, v, gen_force are finite float64 vectors (n,) (see :meth:`check_vector`)."""
        if self.has_springs:
            gen_force = gen_force - self.spring_force(q)
        qp, vp, fp = self.configuration_unchecked(q), self.to_tangent(v), self.to_tangent(gen_force)
        return np.array(self.from_tangent(pin.aba(self.model, self.data, qp, vp, fp)))

    # ------------------------------------------------------------------ paper quantities
    def coupling_matrix(self, q: ArrayLike) -> FloatArray:
        """:math:`m_{aa}^{-1} m_{au}(q)`, (m, s): the map in eq. (5) [outlag] and (22) [dotvn]."""
        _, m_au, m_aa = self.mass_blocks(q)
        return cast("FloatArray", np.linalg.solve(m_aa, m_au))

    def passive_outputs(self, q: ArrayLike, v: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The passive outputs (y_u, y_a) of Prop. 1, eq. (5) [outlag].

        .. math::

            y_u = -m_{aa}^{-1} m_{au}(q_u) \\dot q_u, \\qquad
            y_a = m_{aa}^{-1} m_{au}(q_u) \\dot q_u + \\dot q_a.
        """
        v = self.check_vector(v, "v")
        w = self.coupling_matrix(q) @ v[: self.s]
        return -w, w + v[self.s :]

    def unactuated_potential(self, q_u: ArrayLike) -> float:
        """:math:`V_u(q_u) := V(q_u, 0) - V(0, 0)` [J], so that V_u(0) = 0.

        Under A4, :math:`V(q) = V(0, 0) + V_a(q_a) + V_u(q_u)`; the constant V(0, 0) (where
        the URDF's origins put the bodies) plays no role in the dynamics or the controller.
        """
        q = self.join(q_u, np.zeros(self.m))
        return self.potential_energy(q) - self.potential_energy(np.zeros(self.n))

    def actuated_potential(self, q_a: ArrayLike) -> float:
        """:math:`V_a(q_a) := V(0, q_a) - V(0, 0)` [J], so that V_a(0) = 0 (see
        :meth:`unactuated_potential`)."""
        q = self.join(np.zeros(self.s), q_a)
        return self.potential_energy(q) - self.potential_energy(np.zeros(self.n))

    def storage_functions(self, q: ArrayLike, v: ArrayLike) -> tuple[float, float]:
        """Storage functions (H_u, H_a) of Prop. 1, eq. (6) [newstofun1]/2 [J].

        .. math::

            H_u = \\tfrac12 \\dot q_u^\\top m_{uu}^s \\dot q_u + V_u(q_u), \\qquad
            H_a = \\tfrac12 \\dot q^\\top M_a(q_u) \\dot q,

        with V_u of :meth:`unactuated_potential`,
        :math:`m^s_{uu} = m_{uu} - m_{au}^\\top m_{aa}^{-1} m_{au}` and
        :math:`M_a` of eq. (8) [ma]. Under A1-A4, :math:`\\dot H_u = u^\\top y_u` and
        :math:`\\dot H_a = u^\\top y_a` with :math:`u = \\tau - \\nabla V_a`.
        """
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        s = self.s
        m_uu, m_au, m_aa = self.mass_blocks(q)
        X = np.linalg.solve(m_aa, m_au)
        mus = m_uu - m_au.T @ X
        vu, va = v[:s], v[s:]
        H_u = 0.5 * float(vu @ mus @ vu) + self.unactuated_potential(q[:s])
        w = X @ vu  # m_aa^{-1} m_au vu
        H_a = 0.5 * float((w + va) @ m_aa @ (w + va))
        return H_u, H_a

    def coupling_potential(
        self, q_u: ArrayLike, *, epsabs: float = COUPLING_EPSABS, epsrel: float = COUPLING_EPSREL
    ) -> FloatArray:
        """V_N(q_u) in R^m with grad V_N = (m_aa^-1 m_au)^T and V_N(0) = 0 (eq. (22) [dotvn]).

        Computed as the line integral along the segment from 0 to q_u,

        .. math::

            V_N(q_u) = \\int_0^1 m_{aa}^{-1} m_{au}(t\\, q_u)\\, q_u \\, dt,

        by Gauss-Legendre quadrature with 12 and 24 nodes (:data:`COUPLING_NODES`); when
        the two differ by more than
        ``epsabs + epsrel |V_N|``, by adaptive Gauss-Kronrod quadrature
        (``scipy.integrate.quad_vec``) to the same tolerance. It is a potential (path
        independent) only when A6 holds; the actuated coordinates are set to 0 (A2 makes M
        independent of them), and m_aa, constant under A3, is taken at q_u = 0 on both
        paths (for a robot that fails A3 this is the potential of m_aa(0)^-1 m_au).
        """
        q_u = self.check_vector(np.atleast_1d(q_u), "q_u", self.s)
        if not np.any(q_u):
            return np.zeros(self.m)
        fine, ok = _gauss_legendre_coupling(self, q_u[None], epsabs, epsrel)
        if ok[0]:
            return fine[0]
        s, q = self.s, np.zeros(self.n)
        pa, pu = self.velocity_index[s:], self.velocity_index[:s]
        # entries (row, col) of Pinocchio's upper triangle holding our block m_au (m, s)
        rows, cols = np.minimum.outer(pa, pu), np.maximum.outer(pa, pu)
        m_aa = self._mass_matrix(self.configuration_unchecked(q))[s:, s:]

        def integrand(t: float) -> FloatArray:
            # m_aa^-1 m_au(t q_u) q_u, m_au read from the upper triangle crba fills
            q[:s] = t * q_u
            Mu = pin.crba(self.model, self.data, self.configuration_unchecked(q))
            return cast("FloatArray", np.linalg.solve(m_aa, Mu[rows, cols] @ q_u))

        from scipy.integrate import quad_vec

        val, _err = quad_vec(integrand, 0.0, 1.0, epsabs=epsabs, epsrel=epsrel)
        return np.asarray(val, dtype=float)

    # ------------------------------------------------------------------ geometry
    @property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry (``pin.GeometryModel``), loaded on first use; it never fails.

        A mesh file that cannot be found (``package://`` without the package directory,
        a relative path that is not there) is replaced by a primitive with the link's
        inertial: a solid box of the same principal moments, a sphere for a point mass,
        with a :class:`MeshNotFoundWarning` naming the files. Meshes are sandboxed
        (:mod:`pidpbc_pin._meshes`): one outside the URDF's folder and the package
        directories, larger than ``max_mesh_bytes`` or not a regular file is drawn as a
        primitive too, and of the files a mesh names only images inside those folders are
        kept, each refusal with a :class:`~pidpbc_pin.errors.MeshRefusedWarning`; Pinocchio
        and MeshCat read sanitised copies in a private temporary folder that lives as long
        as the robot. When Pinocchio cannot load
        the visuals even so (an unreadable mesh), every mesh is replaced; a robot not built
        from a URDF (:meth:`from_model` without visuals) gets one primitive per body.
        """
        if self._visual_model is None or self._mesh_folder is None:
            self._visual_model, self._mesh_folder = _loading.visual_geometry(
                self.model,
                self._visual_model,
                self.model_xml,
                self.package_dirs,
                self.max_mesh_bytes,
                self.source or self.name,
            )
        return self._visual_model

    @functools.cached_property
    def model_xml(self) -> str | None:
        """The URDF document Pinocchio was given, the one the checks read: :attr:`urdf_xml`
        with the changes listed in :attr:`load_notes` (XML entities expanded, a default
        namespace removed, an undeclared ``world`` link added, unnamed materials named,
        missing or placeholder limits opened). The model, the visuals and the joint limits
        are all read from it; another consumer of the URDF (e.g. another simulator) should
        read it too. ``None`` for :meth:`from_model`."""
        if self.urdf_xml is None:
            return None
        return _urdf.normalise(self.urdf_xml, self.source or self.name)[1]

    # ------------------------------------------------------------------ limits and friction
    def _urdf_limit(self, attribute: str, from_model: FloatArray) -> FloatArray:
        """Per coordinate, ``<limit attribute=...>`` of the URDF; inf where it gives none
        (the URDF read once per attribute, a copy of the values returned)."""
        if self.urdf_xml is None:
            vals = self.from_tangent(np.asarray(from_model, dtype=float))
            usable = np.isfinite(vals) & (vals > 0.0) & (vals < PINOCCHIO_NO_LIMIT)
            return np.where(usable, vals, np.inf)
        cache = self.__dict__.setdefault("_urdf_limits", {})
        if attribute not in cache:
            # the document Pinocchio was given (namespace removed, placeholders undeclared)
            cache[attribute] = _loading.declared_limits(
                cast(str, self.model_xml),
                self.coordinate_names,
                attribute,
                self.source or self.name,
            )
        return cast("FloatArray", cache[attribute].copy())

    @property
    def effort_limits(self) -> FloatArray:
        """URDF ``<limit effort>`` per coordinate, (n,) in paper order [N] or [N m].

        ``inf`` where the URDF gives none, and where it gives 0 or a negative value
        (exporters' placeholders for "not set": unactuated joints often carry
        ``effort="0"``, and a CAD export may write it on the actuated joint too).
        """
        return self._urdf_limit("effort", self.model.effortLimit)

    @property
    def velocity_limits(self) -> FloatArray:
        """URDF ``<limit velocity>`` per coordinate, (n,) in paper order [m/s] or [rad/s];
        ``inf`` where the URDF gives none, 0 or a negative value (placeholders)."""
        return self._urdf_limit("velocity", self.model.velocityLimit)

    @property
    def damping_coefficients(self) -> FloatArray:
        """Viscous damping of URDF ``<dynamics damping>`` per coordinate, (n,) in paper order
        [N s/m] or [N m s/rad] (Pinocchio's ``model.damping``, which ``pin.aba`` ignores)."""
        return np.array(self.from_tangent(np.asarray(self.model.damping, dtype=float)))

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, n={self.n}, s={self.s}, m={self.m}, "
            f"q_u={list(self.unactuated_joints)}, q_a={list(self.actuated_joints)})"
        )

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, object]:
        """What pickling sends (e.g. to the worker processes of
        :func:`~pidpbc_pin.simulate_many`): every attribute but the Pinocchio work buffers
        (``pin.Data``) and the visual geometry, which are rebuilt on arrival. The
        ``pin.Model`` pickles itself exactly (Pinocchio's serialization), so a robot whose
        model was edited after loading arrives as it is, not as its URDF says."""
        state = self.__dict__.copy()
        for key in ("data", "_data0", "_urdf_limits", "model_xml"):
            state.pop(key, None)
        # a mappingproxy does not pickle; pickling drops the read-only flag of the arrays
        state.update(_visual_model=None, _mesh_folder=None, springs=dict(self.springs))
        state["_read_only"] = tuple(
            k for k, v in state.items() if isinstance(v, np.ndarray) and not v.flags.writeable
        )
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        for k in state.pop("_read_only", ()):
            _read_only(state[k])
        state["springs"] = types.MappingProxyType(dict(state.get("springs", {})))
        self.__dict__.update(state)
        self.data = self.model.createData()
        self._data0 = self._model0.createData()

    # ------------------------------------------------------------------ buffers
    def last_pinocchio_terms(
        self, q: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """What :meth:`pinocchio_terms` returns, read back from :attr:`data` without
        computing: the upper triangle of M, C and g that the last ``pin.crba``,
        ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity`` on
        :attr:`data` left there (``data.M``, ``data.C``, ``data.g``, Pinocchio's velocity
        order), and the springs' :math:`k (q - q_0)` (n,) at q (paper order, zeros without
        springs).

        For a caller that knows the last pass over :attr:`data` was at (q, v) (e.g. a
        controller tick that owns its robot's data): the terms again at about a third of
        the cost of the three calls (reading ``data.M``, ``data.C``, ``data.g``). No checks.
        """
        spring = self.spring_force(q) if self.has_springs else self._zero_force
        return self.data.M, self.data.C, self.data.g, spring

    def to_iosystem(self, *, damping: bool = True, name: str | None = None) -> NonlinearIOSystem:
        """The plant of eq. (1) [lagr] as a ``control.NonlinearIOSystem``
        (:func:`pidpbc_pin.iosys.robot_iosystem`): inputs ``tau_<joint>`` (actuated joints),
        states and outputs ``q_<joint>`` then ``v_<joint>``."""
        return robot_iosystem(self, damping=damping, name=name)


def require_robot(robot: object, who: str = "robot must be") -> Robot:
    """``robot`` itself when it is a :class:`Robot`, else a :class:`ConfigurationError`
    ``"<who> a pidpbc_pin.Robot ..."`` naming what was given (the one check of the modules
    that take a robot)."""
    if not isinstance(robot, Robot):
        raise ConfigurationError(
            f"{who} a pidpbc_pin.Robot (from Robot.from_urdf or load_model), got "
            f"{type(robot).__name__} {robot!r:.60}"
        )
    return robot


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` itself, made read-only."""
    array.setflags(write=False)
    return array


# ---------------------------------------------------------------------------- python-control
def python_control(feature: str) -> Any:
    try:
        import control
    except ImportError as exc:
        raise ControlUnavailable(exc, feature=feature) from exc
    return control


def signal_names(robot: Robot) -> tuple[list[str], list[str], list[str]]:
    """``q_<joint>`` and ``v_<joint>`` for every coordinate, ``tau_<joint>`` for the actuated."""
    names, act = robot.coordinate_names, robot.actuated_joints
    return [f"q_{c}" for c in names], [f"v_{c}" for c in names], [f"tau_{c}" for c in act]


def robot_iosystem(
    robot: Robot, *, damping: bool = True, name: str | None = None
) -> NonlinearIOSystem:
    """The robot as a ``control.NonlinearIOSystem`` (the plant of eq. (1) [lagr]).

    Args:
        robot: the :class:`~pidpbc_pin.Robot`.
        damping: apply the URDF's viscous damping :math:`-D\\dot q` (as ``simulate`` does by
            default; :attr:`~pidpbc_pin.Robot.damping_coefficients`).
        name: the system's name; default the robot's.

    Returns:
        A system with inputs ``tau_<joint>`` (m, actuated joints) [N] or [N m], states and
        outputs ``q_<joint>`` (n) [rad] or [m], then ``v_<joint>`` (n) [rad/s] or [m/s].

    Raises:
        ControlUnavailable: python-control is not installed.
        ConfigurationError: ``damping`` is not a bool.
    """
    ct = python_control("Robot.to_iosystem()")
    validation.flag("damping", damping)
    n, s = robot.n, robot.s
    D = np.asarray(robot.damping_coefficients, dtype=float) if damping else np.zeros(n)
    q_names, v_names, tau_names = signal_names(robot)

    def updfcn(t: float, x: FloatArray, u: FloatArray, params: object) -> FloatArray:
        q = np.ascontiguousarray(x[:n], dtype=float)
        v = np.ascontiguousarray(x[n:], dtype=float)
        force = -D * v
        force[s:] += u
        return np.concatenate([v, robot.generalized_forward_dynamics(q, v, force)])

    return ct.nlsys(
        updfcn,
        None,  # the output is the state
        inputs=tau_names,
        outputs=q_names + v_names,
        states=q_names + v_names,
        name=name or robot.name,
    )
