"""The robot: a Pinocchio model, which joints are actuated, and the paper's coordinates.

A :class:`Robot` wraps a ``pinocchio.Model`` built from a URDF and exposes the quantities of
Romero, Donaire, Ortega (2018) in the paper's coordinate order ``q = (q_u, q_a)``: the
unactuated coordinates first, then the actuated ones, each group in the URDF tree's joint
order. Every coordinate is one joint angle [rad] or displacement [m]: continuous joints,
which Pinocchio represents by ``(cos, sin)``, are handled in minimal coordinates and mapped
to Pinocchio configurations with ``pin.integrate`` from ``pin.neutral``.

Dynamics (eq. lagr of the paper):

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
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ActuationError, ConfigurationError, URDFError, URDFFileNotFound

__all__ = ["DEFAULT_PRISMATIC_SPAN", "Robot", "Spring"]

#: Half-width [m] of the default sampling box of a prismatic joint without finite limits.
DEFAULT_PRISMATIC_SPAN = 1.0

#: Joint limits larger than this (in absolute value) are treated as "no limit".
_UNLIMITED = 1e3

_SUPPORTED_TYPES = {"revolute", "continuous", "prismatic", "fixed"}
_OUTSIDE_TYPES = {
    "floating": "a floating joint has 6 DOF (a free-flying base)",
    "planar": "a planar joint has 3 DOF",
    "spherical": "a spherical joint has 3 DOF",
}


@dataclass(frozen=True)
class Spring:
    """A linear joint spring, :math:`V_k = \\tfrac12 k (q_i - q_{i,0})^2`.

    Attributes:
        stiffness: k [N/m] for a prismatic joint, [N m/rad] for a revolute one.
        rest: rest position :math:`q_{i,0}` [m] or [rad].
    """

    stiffness: float
    rest: float = 0.0


def _short_source(urdf: str) -> str:
    return "URDF string" if "<" in urdf else urdf


def _read_urdf_text(urdf: str | os.PathLike[str]) -> tuple[str, str | None]:
    """Return (xml_text, path or None). A string containing '<' is XML, else a path."""
    if isinstance(urdf, os.PathLike) or (isinstance(urdf, str) and "<" not in urdf):
        path = os.fspath(urdf)
        if not os.path.isfile(path):
            raise URDFFileNotFound(path)
        with open(path, encoding="utf-8") as f:
            return f.read(), path
    if not isinstance(urdf, str):
        raise URDFError(f"expected a URDF path or XML string, got {type(urdf).__name__}")
    return urdf, None


@dataclass(frozen=True)
class _UrdfInfo:
    robot_name: str
    joint_types: dict[str, str]  # every joint, URDF order
    joint_parent: dict[str, str]
    joint_child: dict[str, str]
    transmission_joints: tuple[str, ...]


def _check_inertial(link: ET.Element, source: str) -> None:
    name = link.get("name", "?")
    inertial = link.find("inertial")
    if inertial is None:
        return
    mass_el = inertial.find("mass")
    if mass_el is not None:
        try:
            mass = float(mass_el.get("value", "0"))
        except ValueError as exc:
            raise URDFError(
                f"link {name!r} has a non-numeric mass {mass_el.get('value')!r}",
                source,
                link=name,
            ) from exc
        if not math.isfinite(mass) or mass < 0.0:
            raise URDFError(
                f"link {name!r} has mass {mass}: a mass must be finite and >= 0",
                source,
                link=name,
            )
    inertia = inertial.find("inertia")
    if inertia is not None:
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        try:
            ixx, ixy, ixz, iyy, iyz, izz = (float(inertia.get(k, "0")) for k in keys)
        except ValueError as exc:
            raise URDFError(f"link {name!r} has a non-numeric inertia", source, link=name) from exc
        if min(ixx, iyy, izz) < 0.0:
            raise URDFError(
                f"link {name!r} has a negative principal moment (ixx, iyy, izz = "
                f"{ixx:.3g}, {iyy:.3g}, {izz:.3g}): not physical",
                source,
                link=name,
            )
        # Tensors that are merely indefinite through rounding are common in real URDFs
        # (e.g. massless sensor links on fixed joints); whether they harm the dynamics is
        # decided on M(q) itself in Robot._check_mass_matrix.


def _parse_urdf(xml: str, source: str) -> _UrdfInfo:
    """Validate the URDF before Pinocchio sees it, with errors that name the cause."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise URDFError(f"malformed XML: {exc}", source) from exc
    if root.tag != "robot":
        raise URDFError(f"root element is <{root.tag}>, expected <robot>", source)
    links = set()
    for link in root.findall("link"):
        lname = link.get("name")
        if not lname:
            raise URDFError("a <link> has no name attribute", source)
        links.add(lname)
        _check_inertial(link, source)
    if not links:
        raise URDFError("the URDF has no <link>", source)
    types: dict[str, str] = {}
    parents: dict[str, str] = {}
    children: dict[str, str] = {}
    for joint in root.findall("joint"):
        jname = joint.get("name")
        if not jname:
            raise URDFError("a <joint> has no name attribute", source)
        jtype = joint.get("type", "")
        parent = joint.find("parent")
        child = joint.find("child")
        plink = parent.get("link") if parent is not None else None
        clink = child.get("link") if child is not None else None
        if plink is None:
            raise URDFError(f"joint {jname!r} has no <parent link=...>", source, joint=jname)
        if clink is None:
            raise URDFError(f"joint {jname!r} has no <child link=...>", source, joint=jname)
        if plink not in links:
            raise URDFError(
                f"joint {jname!r} names parent link {plink!r}, which does not exist",
                source,
                joint=jname,
                link=plink,
            )
        if clink not in links:
            raise URDFError(
                f"joint {jname!r} names child link {clink!r}, which does not exist",
                source,
                joint=jname,
                link=clink,
            )
        if jtype in _OUTSIDE_TYPES:
            raise URDFError(
                f"joint {jname!r} is of type {jtype!r}: {_OUTSIDE_TYPES[jtype]}; the PID-PBC "
                "class needs one-DOF joints whose actuators act on joint coordinates (A1)",
                source,
                joint=jname,
            )
        if jtype not in _SUPPORTED_TYPES:
            raise URDFError(
                f"joint {jname!r} has unknown type {jtype!r}; expected one of "
                + ", ".join(sorted(_SUPPORTED_TYPES)),
                source,
                joint=jname,
            )
        if joint.find("mimic") is not None:
            raise URDFError(
                f"joint {jname!r} is a mimic joint: it couples coordinates by a constraint, "
                "which is outside the class of Romero et al. 2018 (independent coordinates)",
                source,
                joint=jname,
            )
        types[jname] = jtype
        parents[jname] = plink
        children[jname] = clink
    trans: list[str] = []
    for tr in root.findall("transmission"):
        for j in tr.findall("joint"):
            if j.get("name"):
                trans.append(j.get("name"))  # type: ignore[arg-type]
    return _UrdfInfo(root.get("name", "robot"), types, parents, children, tuple(trans))


def _gauss_legendre_01(k: int) -> tuple[tuple[float, float], ...]:
    x, w = np.polynomial.legendre.leggauss(k)
    return tuple(zip((0.5 * (x + 1.0)).tolist(), (0.5 * w).tolist(), strict=False))


_GL12 = _gauss_legendre_01(12)
_GL24 = _gauss_legendre_01(24)


class Robot:
    """An underactuated robot in the coordinates of Romero et al. 2018.

    Build one with :meth:`from_urdf`, :meth:`from_example_robot_data` or
    :func:`pidpbc_pin.load_model`. All arrays are ``float64`` and in the order
    ``q = (q_u, q_a)`` given by :attr:`coordinate_names`.

    The object holds one ``pinocchio.Data`` that its methods reuse: it is not thread-safe.

    Attributes:
        model: the ``pinocchio.Model`` (do not modify it).
        n: number of degrees of freedom.
        s: number of unactuated coordinates.
        m: number of actuated coordinates.
        coordinate_names: joint name of each entry of q.
        actuated_joints / unactuated_joints: joint names of q_a / q_u.
        gravity: gravity vector [m/s^2] in the world frame.
        springs: joint springs, name -> :class:`Spring`.
        name: robot name.
    """

    def __init__(
        self,
        model: pin.Model,
        actuated: Sequence[str],
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, Any] | None = None,
        urdf_xml: str | None = None,
        package_dirs: Sequence[str] = (),
        name: str | None = None,
        source: str | None = None,
    ) -> None:
        self.model = model
        self.name = name or model.name
        self.source = source
        self._urdf_xml = urdf_xml
        self._package_dirs = tuple(str(p) for p in package_dirs)
        self._visual_model: pin.GeometryModel | None = None

        joint_names: list[str] = []
        kinds: list[str] = []
        for jid in range(1, model.njoints):
            jm = model.joints[jid]
            jname = model.names[jid]
            short = jm.shortname()
            if jm.nv != 1:
                why = "a free-flying base" if "FreeFlyer" in short else f"{jm.nv} DOF"
                raise URDFError(
                    f"joint {jname!r} ({short}) has {why}: outside the class, which needs "
                    "one-DOF revolute or prismatic joints actuated on their coordinate (A1)",
                    source,
                    joint=jname,
                )
            if "Mimic" in short:
                raise URDFError(f"joint {jname!r} is a mimic joint: outside the class", source)
            if "RUB" in short or "RevoluteUnbounded" in short:
                kind = "continuous"
            elif short.startswith("JointModelR"):
                kind = "revolute"
            elif short.startswith("JointModelP"):
                kind = "prismatic"
            else:
                raise URDFError(
                    f"joint {jname!r} ({short}) is neither revolute nor prismatic: outside the "
                    "class",
                    source,
                    joint=jname,
                )
            joint_names.append(jname)
            kinds.append(kind)
        if not joint_names:
            raise URDFError("the robot has no movable joint", source)
        self.joint_names: tuple[str, ...] = tuple(joint_names)

        actuated = list(actuated)
        if not actuated:
            raise ActuationError("the set of actuated joints is empty", self.joint_names)
        seen = set()
        for j in actuated:
            if j not in self.joint_names:
                raise ActuationError(f"unknown actuated joint {j!r}", self.joint_names)
            if j in seen:
                raise ActuationError(f"actuated joint {j!r} is listed twice", self.joint_names)
            seen.add(j)
        if len(seen) == len(self.joint_names):
            raise ActuationError(
                f"every joint is actuated ({len(seen)} of {len(seen)}): the robot is fully "
                "actuated, not underactuated; leave at least one joint unactuated"
            )
        self.actuated_joints = tuple(j for j in self.joint_names if j in seen)
        self.unactuated_joints = tuple(j for j in self.joint_names if j not in seen)
        self.coordinate_names = self.unactuated_joints + self.actuated_joints
        self.n = len(self.coordinate_names)
        self.m = len(self.actuated_joints)
        self.s = self.n - self.m

        # idx[i] = Pinocchio velocity index of our coordinate i.
        jid_of = {model.names[j]: j for j in range(1, model.njoints)}
        kind_of = dict(zip(self.joint_names, kinds, strict=False))
        self._idx = np.array([model.joints[jid_of[c]].idx_v for c in self.coordinate_names])
        self._identity_order = bool(np.all(self._idx == np.arange(self.n)))
        self._inv_idx = np.argsort(self._idx)
        # entries (row, col) of Pinocchio's upper triangle holding our block m_au (m, s)
        pa = self._idx[self.s :][:, None]
        pu = self._idx[: self.s][None, :]
        self._coupling_index = (np.minimum(pa, pu), np.maximum(pa, pu))
        self.joint_kinds = tuple(kind_of[c] for c in self.coordinate_names)
        self._plain_config = model.nq == model.nv  # no continuous joint
        self._neutral = pin.neutral(model)

        if gravity is not None:
            g = np.asarray(gravity, dtype=float).reshape(-1)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise ConfigurationError(f"gravity must be 3 finite numbers, got {gravity!r}")
            model.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
        self.gravity = np.array(model.gravity.linear, dtype=float)
        self.gravity.setflags(write=False)

        self.springs: dict[str, Spring] = {}
        k = np.zeros(self.n)
        rest = np.zeros(self.n)
        for jname, spec in dict(springs or {}).items():
            if jname not in self.coordinate_names:
                raise ActuationError(f"spring on unknown joint {jname!r}", self.joint_names)
            sp = (
                spec
                if isinstance(spec, Spring)
                else (Spring(*spec) if isinstance(spec, (tuple, list)) else Spring(float(spec)))
            )
            sp = Spring(float(sp.stiffness), float(sp.rest))
            if not (math.isfinite(sp.stiffness) and math.isfinite(sp.rest)):
                raise ConfigurationError(f"spring on {jname!r} must be finite, got {spec!r}")
            self.springs[jname] = sp
            i = self.coordinate_names.index(jname)
            k[i], rest[i] = sp.stiffness, sp.rest
        self._k, self._rest = k, rest
        self._has_springs = bool(np.any(k != 0.0))

        self.data = model.createData()
        self._model0 = pin.Model(model)
        self._model0.gravity = pin.Motion.Zero()
        self._data0 = self._model0.createData()
        self._check_mass_matrix()

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_urdf(
        cls,
        urdf: str | os.PathLike[str],
        actuated: Sequence[str] | None = None,
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, Any] | None = None,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
        name: str | None = None,
    ) -> Robot:
        """Load a robot from a URDF file path or an XML string.

        Args:
            urdf: path to a ``.urdf`` file, or the XML itself (any string containing ``<``).
            actuated: names of the actuated joints. When ``None``, they are read from the
                URDF's ``<transmission>`` elements.
            gravity: gravity vector [m/s^2], default ``(0, 0, -9.81)``.
            springs: joint springs ``{joint: k}`` or ``{joint: (k, rest)}``, k in [N/m] or
                [N m/rad].
            package_dirs: directories to resolve ``package://`` mesh URIs (visuals only).
            name: robot name (default: the URDF's).

        Raises:
            URDFError: missing file, malformed XML, dangling links, joints outside the class.
            ActuationError: unknown, empty or complete actuated set.
        """
        xml, path = _read_urdf_text(urdf)
        source = path or _short_source(xml)
        info = _parse_urdf(xml, source)
        movable = [j for j, t in info.joint_types.items() if t != "fixed"]
        if actuated is None:
            if not info.transmission_joints:
                raise ActuationError(
                    "no actuated joints given and the URDF has no <transmission> elements; "
                    "pass actuated=[...]",
                    movable,
                )
            actuated = list(info.transmission_joints)
        else:
            if isinstance(actuated, str):
                actuated = [actuated]
            for j in actuated:
                if j in info.joint_types and info.joint_types[j] == "fixed":
                    raise ActuationError(f"joint {j!r} is fixed and cannot be actuated", movable)
        try:
            model = pin.buildModelFromXML(xml)
        except Exception as exc:  # Pinocchio/urdfdom raise RuntimeError or ValueError
            raise URDFError(f"Pinocchio could not build the model: {exc}", source) from exc
        if path is not None:
            dirs = [str(p) for p in package_dirs] + [str(Path(path).resolve().parent)]
        else:
            dirs = [str(p) for p in package_dirs]
        return cls(
            model,
            actuated,
            gravity=gravity,
            springs=springs,
            urdf_xml=xml,
            package_dirs=dirs,
            name=name or info.robot_name,
            source=source,
        )

    @classmethod
    def from_example_robot_data(
        cls,
        name: str,
        actuated: Sequence[str] | None = None,
        *,
        gravity: Iterable[float] | None = None,
        springs: Mapping[str, Any] | None = None,
    ) -> Robot:
        """Load a model of the ``example-robot-data`` package by its loader name.

        Only the URDF is read (no meshes are loaded until a visualiser asks for them). A
        model whose loader adds a free-flyer root joint is reported as outside the class.

        Raises:
            URDFError: unknown name, SDF-only model, floating base or other joints outside
                the class.
        """
        try:
            from example_robot_data import robots_loader
        except ImportError as exc:  # pragma: no cover - declared dependency
            raise URDFError(
                "example-robot-data is not installed: pip install example-robot-data-loaders"
            ) from exc
        loaders = robots_loader.ROBOTS
        if name not in loaders:
            raise URDFError(
                f"unknown example-robot-data model {name!r}; available: "
                + ", ".join(sorted(loaders))
            )
        loader = loaders[name]
        if not loader.urdf_filename:
            raise URDFError(
                f"example-robot-data model {name!r} ships only as SDF "
                f"({loader.sdf_filename}); pidpbc_pin loads URDF",
                name,
            )
        rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
        model_path = loader.model_path or robots_loader.getModelPath(rel)
        path = os.path.join(model_path, rel)
        if loader.free_flyer:
            raise URDFError(
                f"example-robot-data model {name!r} has a floating base (its loader adds a "
                "free-flyer root joint, 6 DOF, unactuated and not of the form A1-A4): outside "
                "the class of Romero et al. 2018",
                name,
                joint="root_joint",
            )
        robot = cls.from_urdf(
            path,
            actuated,
            gravity=gravity,
            springs=springs,
            package_dirs=[os.path.join(model_path, "..", "..")],
            name=name,
        )
        return robot

    # ------------------------------------------------------------------ coordinates
    def _check_vector(self, x: Any, what: str = "q", size: int | None = None) -> np.ndarray:
        size = self.n if size is None else size
        if (
            type(x) is np.ndarray
            and x.dtype == np.float64
            and x.shape == (size,)
            and math.isfinite(x.dot(x))
        ):
            # fast path for hot loops; an overflow of the dot product (|x| > 1e154) only
            # sends x to the full check below
            return x
        arr = np.asarray(x, dtype=float)
        if arr.ndim != 1 or arr.shape[0] != size:
            names = self.coordinate_names if size == self.n else None
            extra = f" (coordinates {names})" if names else ""
            raise ConfigurationError(f"{what} has shape {arr.shape}; expected ({size},){extra}")
        if not np.all(np.isfinite(arr)):
            bad = [int(i) for i in np.flatnonzero(~np.isfinite(arr))]
            if size == self.n:
                which = ", ".join(self.coordinate_names[i] for i in bad)
            else:
                which = ", ".join(map(str, bad))
            raise ConfigurationError(f"{what} has non-finite entries (NaN or inf) at {which}")
        return arr

    def _to_tangent(self, x: np.ndarray) -> np.ndarray:
        # out[idx] = x, as one gather with the inverse permutation (a hot path of simulate)
        return x if self._identity_order else x[self._inv_idx]

    def _from_tangent(self, x: np.ndarray) -> np.ndarray:
        return x if self._identity_order else x[self._idx]

    def _perm_matrix(self, mat: np.ndarray) -> np.ndarray:
        return mat if self._identity_order else mat[np.ix_(self._idx, self._idx)]

    def configuration(self, q: Any) -> np.ndarray:
        """Pinocchio configuration vector (size ``model.nq``) of minimal coordinates q.

        Implements :math:`q_{pin} = \\mathrm{integrate}(\\mathrm{neutral}, q)`, so a continuous
        joint's angle becomes ``(cos, sin)``.
        """
        q = self._check_vector(q)
        return self._configuration(q)

    def _configuration(self, q: np.ndarray) -> np.ndarray:
        dq = self._to_tangent(q)
        if self._plain_config:
            # the gather of a permuted order is already a fresh array
            return dq if dq is not q else np.array(dq, dtype=float)
        return pin.integrate(self.model, self._neutral, dq)

    def minimal_coordinates(self, q_pin: Any) -> np.ndarray:
        """Inverse of :meth:`configuration`: angles in (-pi, pi] for continuous joints."""
        q_pin = np.asarray(q_pin, dtype=float)
        if q_pin.shape != (self.model.nq,):
            raise ConfigurationError(
                f"Pinocchio configuration has shape {q_pin.shape}; expected ({self.model.nq},)"
            )
        return self._from_tangent(pin.difference(self.model, self._neutral, q_pin))

    def split(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """Split a vector of size n into its (unactuated, actuated) parts."""
        x = np.asarray(x, dtype=float)
        return x[: self.s], x[self.s :]

    def join(self, x_u: Any, x_a: Any) -> np.ndarray:
        """Concatenate (x_u, x_a) into a vector of size n."""
        x_u = self._check_vector(np.atleast_1d(x_u), "q_u", self.s)
        x_a = self._check_vector(np.atleast_1d(x_a), "q_a", self.m)
        return np.concatenate([x_u, x_a])

    def default_domain(self) -> tuple[np.ndarray, np.ndarray]:
        """Default sampling box (lower, upper) per coordinate.

        The URDF joint limits; continuous joints and revolute joints without finite limits
        get [-pi, pi]; prismatic joints without finite limits get
        +-:data:`DEFAULT_PRISMATIC_SPAN` [m].
        """
        lo = np.empty(self.n)
        hi = np.empty(self.n)
        jid_of = {self.model.names[j]: j for j in range(1, self.model.njoints)}
        for i, (c, kind) in enumerate(zip(self.coordinate_names, self.joint_kinds, strict=False)):
            jm = self.model.joints[jid_of[c]]
            if kind == "continuous":
                lo[i], hi[i] = -np.pi, np.pi
                continue
            low = float(self.model.lowerPositionLimit[jm.idx_q])
            up = float(self.model.upperPositionLimit[jm.idx_q])
            ok = math.isfinite(low) and math.isfinite(up) and abs(low) < _UNLIMITED
            ok = ok and abs(up) < _UNLIMITED and up > low
            if ok:
                lo[i], hi[i] = low, up
            elif kind == "revolute":
                lo[i], hi[i] = -np.pi, np.pi
            else:
                lo[i], hi[i] = -DEFAULT_PRISMATIC_SPAN, DEFAULT_PRISMATIC_SPAN
        return lo, hi

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: Any) -> np.ndarray:
        """Inertia matrix M(q), (n, n), from ``pin.crba`` (eq. lagr, Mblocks)."""
        q = self._check_vector(q)
        return self._mass_matrix(self._configuration(q))

    def _mass_matrix(self, qp: np.ndarray) -> np.ndarray:
        M = pin.crba(self.model, self.data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        return self._perm_matrix(M)

    def mass_blocks(self, q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Blocks (m_uu, m_au, m_aa) of M(q), eq. Mblocks: shapes (s,s), (m,s), (m,m)."""
        M = self.mass_matrix(q)
        s = self.s
        return M[:s, :s], M[s:, :s], M[s:, s:]

    def coriolis_matrix(self, q: Any, v: Any) -> np.ndarray:
        """Coriolis matrix C(q, v) from Christoffel symbols (``pin.computeCoriolisMatrix``)."""
        q = self._check_vector(q)
        v = self._check_vector(v, "v")
        C = pin.computeCoriolisMatrix(
            self.model, self.data, self._configuration(q), self._to_tangent(v)
        )
        return self._perm_matrix(np.array(C))

    def potential_energy(self, q: Any) -> float:
        """V(q) [J]: gravity (``pin.computePotentialEnergy``) plus joint springs."""
        q = self._check_vector(q)
        V = float(pin.computePotentialEnergy(self.model, self.data, self._configuration(q)))
        if self._has_springs:
            d = q - self._rest
            V += 0.5 * float(np.dot(self._k * d, d))
        return V

    def potential_gradient(self, q: Any) -> np.ndarray:
        """grad V(q), (n,) [N] or [N m]: ``pin.computeGeneralizedGravity`` plus springs."""
        q = self._check_vector(q)
        return self._potential_gradient(q, self._configuration(q))

    def _potential_gradient(self, q: np.ndarray, qp: np.ndarray) -> np.ndarray:
        g = self._from_tangent(pin.computeGeneralizedGravity(self.model, self.data, qp))
        g = np.array(g, dtype=float)
        if self._has_springs:
            g += self._k * (q - self._rest)
        return g

    def potential_hessian(self, q: Any) -> np.ndarray:
        """Hessian of V(q), (n, n), from ``pin.computeGeneralizedGravityDerivatives``."""
        q = self._check_vector(q)
        H = pin.computeGeneralizedGravityDerivatives(self.model, self.data, self._configuration(q))
        H = self._perm_matrix(np.array(H))
        if self._has_springs:
            H = H + np.diag(self._k)
        return H

    def mass_matrix_derivatives(self, q: Any) -> np.ndarray:
        """dM/dq as an array ``D`` of shape (n, n, n) with ``D[:, :, k] = dM/dq_k``.

        Analytical: column j of M is the RNEA torque at zero velocity and gravity with
        acceleration e_j, so ``pin.computeRNEADerivatives(q, 0, e_j)`` gives d(M e_j)/dq.
        """
        q = self._check_vector(q)
        qp = self._configuration(q)
        n = self.n
        D = np.empty((n, n, n))  # Pinocchio's order first, reordered once at the end
        zero = np.zeros(n)
        a = np.zeros(n)
        for j in range(n):
            a[:] = 0.0
            a[j] = 1.0
            dtau_dq, _, _ = pin.computeRNEADerivatives(self._model0, self._data0, qp, zero, a)
            D[:, j, :] = dtau_dq
        if not self._identity_order:
            idx = self._idx
            D = D[np.ix_(idx, idx, idx)]
        return D

    def forward_dynamics(self, q: Any, v: Any, tau: Any) -> np.ndarray:
        """Accelerations qdd (n,) for actuated forces tau (m,), by ``pin.aba`` (eq. lagr)."""
        q = self._check_vector(q)
        v = self._check_vector(v, "v")
        tau = self._check_vector(np.atleast_1d(tau), "tau", self.m)
        full = np.zeros(self.n)
        full[self.s :] = tau
        return self._forward_dynamics(q, v, full)

    def _forward_dynamics(self, q: np.ndarray, v: np.ndarray, gen_force: np.ndarray) -> np.ndarray:
        """qdd for a generalised force (n,) in our order (springs subtracted here)."""
        if self._has_springs:
            gen_force = gen_force - self._k * (q - self._rest)
        qdd = pin.aba(
            self.model,
            self.data,
            self._configuration(q),
            self._to_tangent(v),
            self._to_tangent(gen_force),
        )
        return np.array(self._from_tangent(qdd))

    # ------------------------------------------------------------------ paper quantities
    def coupling_matrix(self, q: Any) -> np.ndarray:
        """:math:`m_{aa}^{-1} m_{au}(q)`, (m, s): the map in eq. outlag and dotvn."""
        _, m_au, m_aa = self.mass_blocks(q)
        return np.linalg.solve(m_aa, m_au)

    def passive_outputs(self, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray]:
        """The passive outputs (y_u, y_a) of Prop. 1, eq. outlag.

        .. math::

            y_u = -m_{aa}^{-1} m_{au}(q_u) \\dot q_u, \\qquad
            y_a = m_{aa}^{-1} m_{au}(q_u) \\dot q_u + \\dot q_a.
        """
        v = self._check_vector(v, "v")
        Gam = self.coupling_matrix(q)
        w = Gam @ v[: self.s]
        return -w, w + v[self.s :]

    def unactuated_potential(self, q_u: Any) -> float:
        """:math:`V_u(q_u) := V(q_u, 0) - V(0, 0)` [J], so that V_u(0) = 0.

        Under A4, :math:`V(q) = V(0, 0) + V_a(q_a) + V_u(q_u)`; the constant V(0, 0) (where
        the URDF's origins put the bodies) plays no role in the dynamics or the controller.
        """
        q_u = self._check_vector(np.atleast_1d(q_u), "q_u", self.s)
        zero = np.zeros(self.n)
        return self.potential_energy(
            np.concatenate([q_u, np.zeros(self.m)])
        ) - self.potential_energy(zero)

    def actuated_potential(self, q_a: Any) -> float:
        """:math:`V_a(q_a) := V(0, q_a) - V(0, 0)` [J], so that V_a(0) = 0 (see
        :meth:`unactuated_potential`)."""
        q_a = self._check_vector(np.atleast_1d(q_a), "q_a", self.m)
        zero = np.zeros(self.n)
        return self.potential_energy(
            np.concatenate([np.zeros(self.s), q_a])
        ) - self.potential_energy(zero)

    def storage_functions(self, q: Any, v: Any) -> tuple[float, float]:
        """Storage functions (H_u, H_a) of Prop. 1, eq. newstofun1/2 [J].

        .. math::

            H_u = \\tfrac12 \\dot q_u^\\top m_{uu}^s \\dot q_u + V_u(q_u), \\qquad
            H_a = \\tfrac12 \\dot q^\\top M_a(q_u) \\dot q,

        with V_u of :meth:`unactuated_potential`,
        :math:`m^s_{uu} = m_{uu} - m_{au}^\\top m_{aa}^{-1} m_{au}` and
        :math:`M_a` of eq. ma. Under A1-A4, :math:`\\dot H_u = u^\\top y_u` and
        :math:`\\dot H_a = u^\\top y_a` with :math:`u = \\tau - \\nabla V_a`.
        """
        q = self._check_vector(q)
        v = self._check_vector(v, "v")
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
        self, q_u: Any, *, epsabs: float = 1e-13, epsrel: float = 1e-12
    ) -> np.ndarray:
        """V_N(q_u) in R^m with grad V_N = (m_aa^-1 m_au)^T and V_N(0) = 0 (eq. dotvn).

        Computed as the line integral along the segment from 0 to q_u,

        .. math::

            V_N(q_u) = \\int_0^1 m_{aa}^{-1} m_{au}(t\\, q_u)\\, q_u \\, dt,

        by Gauss-Legendre quadrature with 12 and 24 nodes; when the two differ by more than
        ``epsabs + epsrel |V_N|``, by adaptive Gauss-Kronrod quadrature
        (``scipy.integrate.quad_vec``) to the same tolerance. It is a potential (path
        independent) only when A6 holds; the actuated coordinates are set to 0 (A2 makes M
        independent of them).
        """
        q_u = self._check_vector(np.atleast_1d(q_u), "q_u", self.s)
        if not np.any(q_u):
            return np.zeros(self.m)
        s = self.s
        rows, cols = self._coupling_index
        q = np.zeros(self.n)
        model, data = self.model, self.data

        def m_au_qu(t: float) -> np.ndarray:
            # m_au(t q_u) q_u, read from the upper triangle crba fills (no symmetrisation)
            q[:s] = t * q_u
            Mu = pin.crba(model, data, self._configuration(q))
            return Mu[rows, cols] @ q_u

        m_aa = self._mass_matrix(self._configuration(q))[s:, s:]
        coarse = np.linalg.solve(m_aa, sum(w * m_au_qu(t) for t, w in _GL12))
        fine = np.linalg.solve(m_aa, sum(w * m_au_qu(t) for t, w in _GL24))
        if np.all(np.abs(fine - coarse) <= epsabs + epsrel * np.abs(fine)):
            return np.asarray(fine, dtype=float)

        def integrand(t: float) -> np.ndarray:
            q[:s] = t * q_u
            M = self._mass_matrix(self._configuration(q))
            return np.linalg.solve(M[s:, s:], M[s:, :s] @ q_u)

        from scipy.integrate import quad_vec

        val, _err = quad_vec(integrand, 0.0, 1.0, epsabs=epsabs, epsrel=epsrel)
        return np.asarray(val, dtype=float)

    # ------------------------------------------------------------------ geometry
    @property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry (``pin.GeometryModel``), loaded on first use."""
        if self._visual_model is None:
            if self._urdf_xml is None:
                raise URDFError("this robot was not built from a URDF: no visual geometry")
            try:
                self._visual_model = pin.buildGeomFromUrdfString(
                    self.model,
                    self._urdf_xml,
                    pin.GeometryType.VISUAL,
                    package_dirs=list(self._package_dirs),
                )
            except Exception as exc:
                raise URDFError(f"could not load the visual geometry: {exc}", self.source) from exc
        return self._visual_model

    @property
    def urdf_xml(self) -> str | None:
        """The URDF text the robot was built from."""
        return self._urdf_xml

    # ------------------------------------------------------------------ checks
    def _check_mass_matrix(self) -> None:
        """Raise URDFError naming the joint/link whose inertia makes M singular."""
        rng = np.random.default_rng(12345)
        lo, hi = self.default_domain()
        qs = [np.zeros(self.n)] + [rng.uniform(lo, hi) for _ in range(4)]
        jid_of = {self.model.names[j]: j for j in range(1, self.model.njoints)}
        for q in qs:
            M = self._mass_matrix(self._configuration(q))
            scale = max(float(np.max(np.abs(np.diag(M)))), 1e-300)
            w, V = np.linalg.eigh(M)
            if w[0] > 1e-10 * scale:
                continue
            i = int(np.argmax(np.abs(V[:, 0])))
            jname = self.coordinate_names[i]
            jid = jid_of[jname]
            child_frames = [
                f.name
                for f in self.model.frames
                if f.parentJoint == jid and f.type == pin.FrameType.BODY
            ]
            link = child_frames[0] if child_frames else "?"
            raise URDFError(
                f"the inertia matrix is singular (smallest eigenvalue {w[0]:.3g}, largest "
                f"diagonal {scale:.3g}) at q = {np.array2string(q, precision=3)}: the bodies "
                f"moved by joint {jname!r} (child link {link!r}) carry no mass or inertia "
                "along its axis",
                self.source,
                joint=jname,
                link=link,
            )

    # ------------------------------------------------------------------ limits and friction
    def _urdf_limit(self, attribute: str, from_model: np.ndarray) -> np.ndarray:
        """Per coordinate, ``<limit attribute=...>`` of the URDF; inf where it gives none."""
        out = np.full(self.n, np.inf)
        if self._urdf_xml is not None:
            try:
                root = ET.fromstring(self._urdf_xml)
            except ET.ParseError:  # pragma: no cover - parsed once already
                root = None
            given: dict[str, float] = {}
            for joint in [] if root is None else root.findall("joint"):
                lim = joint.find("limit")
                if lim is not None and lim.get(attribute) is not None:
                    try:
                        given[joint.get("name", "")] = float(lim.get(attribute, ""))
                    except ValueError:
                        continue
            for i, c in enumerate(self.coordinate_names):
                if c in given and math.isfinite(given[c]):
                    out[i] = abs(given[c])
            return out
        vals = self._from_tangent(np.asarray(from_model, dtype=float))
        return np.where(np.isfinite(vals) & (np.abs(vals) < 1e300), np.abs(vals), np.inf)

    @property
    def effort_limits(self) -> np.ndarray:
        """URDF ``<limit effort>`` per coordinate, (n,) in paper order [N] or [N m].

        ``inf`` where the URDF gives none; unactuated joints often carry ``effort="0"``.
        """
        return self._urdf_limit("effort", self.model.effortLimit)

    @property
    def velocity_limits(self) -> np.ndarray:
        """URDF ``<limit velocity>`` per coordinate, (n,) in paper order [m/s] or [rad/s];
        ``inf`` where the URDF gives none."""
        return self._urdf_limit("velocity", self.model.velocityLimit)

    @property
    def damping_coefficients(self) -> np.ndarray:
        """Viscous damping of URDF ``<dynamics damping>`` per coordinate, (n,) in paper order
        [N s/m] or [N m s/rad] (Pinocchio's ``model.damping``, which ``pin.aba`` ignores)."""
        return np.array(self._from_tangent(np.asarray(self.model.damping, dtype=float)))

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, n={self.n}, s={self.s}, m={self.m}, "
            f"q_u={list(self.unactuated_joints)}, q_a={list(self.actuated_joints)})"
        )
