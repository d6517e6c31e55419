"""MuJoCo as a second physics engine: the robot's own URDF simulated by MuJoCo.

:class:`MujocoPlant` loads the URDF a :class:`~pidpbc_pin.Robot` was built from into
MuJoCo (``mujoco.MjModel.from_xml_string`` with a ``<mujoco><compiler/></mujoco>`` block)
and exposes its state in the paper's coordinate order q = (q_u, q_a).
:func:`run_mujoco` is the engine behind ``simulate(ctrl, q0, engine="mujoco",
feedback=Feedback(control_period=T))`` (and :func:`simulate_mujoco`, the same call with
MuJoCo's defaults): it closes the loop with any controller of the engine's protocol
(:class:`~pidpbc_pin.simulation.protocol.Controller`) as a digital controller would, with
the Pinocchio engine's own sampled-data controller side: the torque is computed at the
ticks :math:`t_k = kT`, held over the tick (zero-order hold), while MuJoCo integrates the
motion with its fixed-step RK4 integrator, ``substeps`` physics steps per tick.
Any ``t_final``, output times and set-point times are accepted: the ticks stay at
:math:`kT`, an interval ending off that grid (up to ``t_final`` or a set-point time) is
integrated in equal shortened steps (``opt.timestep`` set for them) so that the run ends
on ``t_final`` exactly, and an output time inside a step is the state of one RK4 step of
the partial length from the step's start (not an interpolation; the error is the run's
own O(h^4)); see :func:`run_mujoco`.

What the MuJoCo model keeps and drops, so that it is the same mechanism as Pinocchio's
(eq. (1) [lagr]: :math:`M(q)\\ddot q + C(q,\\dot q)\\dot q + \\nabla V(q) = G\\tau`):

- **inertias** are the URDF's, read with ``inertiafromgeom="false"`` (geometry never adds
  mass). MuJoCo refuses a moving body whose mass or a principal moment is below
  ``mjMINVAL`` (point masses, massless joint frames such as a crane's universal joint):
  such a link gets ``min_mass`` [kg] and its inertia tensor :math:`I + (\\delta -
  \\lambda_{min}(I))\\,\\mathbb 1` with :math:`\\delta` = ``min_inertia`` [kg m^2]; the
  change of M(q) is of that size (listed in :attr:`MujocoPlant.adjusted_links`);
- **gravity** is the Robot's; **joint springs** of the Robot become MuJoCo joint stiffness
  and spring reference;
- **contacts and joint limits** are disabled (``mjDSBL_CONTACT``, ``mjDSBL_LIMIT``): the
  Pinocchio model has neither (pass ``joint_limits=True`` to enforce the URDF's limits);
  MuJoCo's **auto-reset** on a bad acceleration is disabled so that a diverging run shows
  as NaN instead of silently restarting; no actuators, armature or damping are added, the
  torque enters as a generalised force (``qfrc_applied``). A URDF's ``<dynamics damping
  friction>`` is kept as MuJoCo reads it, since the URDF asks for it (``damping=False``,
  ``friction=False`` drop them; the Pinocchio engine applies the damping, not the
  friction, and ``simulate(..., engine="mujoco")`` does the same);
- **continuous joints** are MuJoCo hinges (an angle, as the library's minimal coordinates);
- **meshes**: ``package://`` and relative file names are resolved against the Robot's
  package directories and the URDF's folder; a visual or collision element whose mesh is
  missing or in a format MuJoCo does not read is dropped with a warning (geometry never
  touches the dynamics here).

MuJoCo is an optional dependency: ``pip install pidpbc_pin[mujoco]``. Importing
:mod:`pidpbc_pin` never imports it; this module imports it on first use.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .. import _meshes, validation
from .._lazy import LazyModule
from ..errors import ConfigurationError, MeshWarning, SimulationError, URDFError
from ..protocols import FloatArray
from ..robot import Robot
from .assemble import assemble
from .closed_loop import ClosedLoop, NonFinite, check_initial_law, progress_reporter, run_loop
from .engine import ENGINES, simulate
from .options import Options, given, set_field
from .protocol import Controller
from .sampled import _Ticker, march
from .trajectory import Trajectory

# MuJoCo is imported by the first plant built (MujocoPlant says how to install it)
if TYPE_CHECKING:
    import mujoco
else:
    mujoco = LazyModule("mujoco", hint="pip install 'pidpbc_pin[mujoco]'")

__all__ = ["MeshWarning", "MujocoPlant", "run_mujoco", "simulate_mujoco"]

#: Mesh formats MuJoCo decodes.
_MESH_FORMATS = (".stl", ".obj", ".msh")
_UNREAD = f"not found or not a format MuJoCo reads ({', '.join(_MESH_FORMATS)})"
_COMPILER = (
    '<compiler angle="radian" discardvisual="false" fusestatic="false" '
    'inertiafromgeom="false" strippath="false" balanceinertia="false"/>'
)


# ---------------------------------------------------------------------------- URDF -> MJCF
def _child(parent: ET.Element, tag: str, **defaults: str) -> ET.Element:
    """The first ``tag`` child of ``parent``, made (with the attributes ``defaults``) if none."""
    found = parent.find(tag)
    return ET.SubElement(parent, tag, defaults) if found is None else found


def _floor_inertial(
    link: ET.Element, min_mass: float, min_inertia: float
) -> tuple[float, float] | None:
    """Raise the mass to min_mass and the smallest principal moment to min_inertia.

    The tensor gets :math:`(\\delta - \\lambda_{min})\\mathbb 1` added (same principal axes,
    triangle inequality kept). Returns (added mass [kg], added moment [kg m^2]) or None.
    """
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    inertial = _child(link, "inertial")
    mass_el = _child(inertial, "mass", value="0")
    inertia_el = _child(inertial, "inertia", **dict.fromkeys(keys, "0"))
    mass = float(mass_el.get("value", "0"))
    xx, xy, xz, yy, yz, zz = (float(inertia_el.get(k, "0")) for k in keys)
    lam = float(np.linalg.eigvalsh(np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]))[0])
    dm, di = max(min_mass - mass, 0.0), max(min_inertia - lam, 0.0)
    if dm == 0.0 and di == 0.0:
        return None
    mass_el.set("value", repr(mass + dm))
    for k in ("ixx", "iyy", "izz"):
        inertia_el.set(k, repr(float(inertia_el.get(k, "0")) + di))
    return dm, di


def _drop_missing_meshes(root: ET.Element, robot: Robot, source: str) -> list[tuple[str, str]]:
    """Meshes resolved inside the robot's folders (:func:`pidpbc_pin._meshes.resolve_mesh`:
    the URDF's folder and ``package_dirs``, at most ``robot.max_mesh_bytes``) get their
    absolute path; the others are left out, as (link, file name), with a
    :class:`~pidpbc_pin.errors.MeshWarning` (to the caller of :class:`MujocoPlant`)."""
    dropped = []
    dirs = tuple(robot.package_dirs)
    for link in root.iter("link"):
        for elem in [*link.findall("visual"), *link.findall("collision")]:
            mesh = elem.find("geometry/mesh")
            if mesh is None:
                continue
            fname = mesh.get("filename", "")
            path, refused = _meshes.resolve_mesh(fname, dirs, robot.max_mesh_bytes, source)
            if path is not None and os.path.splitext(path)[1].lower() in _MESH_FORMATS:
                mesh.set("filename", path)
                continue
            why = f"refused: {refused}" if refused else _UNREAD
            link.remove(elem)
            dropped.append((link.get("name", "?"), fname))
            warnings.warn(
                f"link {dropped[-1][0]!r}: mesh {fname!r} {why}; its geometry is left out of "
                "the MuJoCo model (the dynamics do not depend on it)",
                MeshWarning,
                stacklevel=4,
            )
    return dropped


def _prepare_urdf(
    robot: Robot, min_mass: float, min_inertia: float, limits: bool
) -> tuple[str, list[tuple[str, float, float]], list[tuple[str, str]]]:
    """The Robot's URDF with MuJoCo's compiler block, floored inertials, resolved meshes
    (and without joint ranges unless ``limits``); the links whose inertial was raised, as
    (link, added mass, added moment), and the meshes left out, as (link, file name, why)."""
    xml = robot.model_xml
    if xml is None:
        raise URDFError(
            "this robot was not built from a URDF (Robot.urdf_xml is None): MuJoCo needs the "
            "URDF text; build it with Robot.from_urdf or pidpbc_pin.load_model",
            getattr(robot, "source", None),
        )
    root = ET.fromstring(xml.encode("utf-8") if isinstance(xml, str) else xml)
    for old in root.findall("mujoco"):
        root.remove(old)
    moving = {child.get("link") for child in root.findall(".//joint[@type!='fixed']/child")}
    adjusted = [
        (link.get("name", "?"), *added)
        for link in root.iter("link")
        if link.get("name", "?") in moving
        and (added := _floor_inertial(link, min_mass, min_inertia)) is not None
    ]
    dropped = _drop_missing_meshes(root, robot, robot.source or robot.name)
    if not limits:  # unlimited joints, as Pinocchio's dynamics (and no MuJoCo range warnings)
        for lim in root.iter("limit"):
            lim.attrib.pop("lower", None)
            lim.attrib.pop("upper", None)
    root.insert(0, ET.fromstring(f"<mujoco>{_COMPILER}</mujoco>"))
    return ET.tostring(root, encoding="unicode"), adjusted, dropped


# ---------------------------------------------------------------------------- the plant
class MujocoPlant:
    """A robot's URDF simulated by MuJoCo, with its state in the paper's order q = (q_u, q_a).

    Args:
        robot: the :class:`~pidpbc_pin.Robot` whose URDF, gravity and springs are used.
        timestep: MuJoCo's physics step h [s] (``model.opt.timestep``).
        integrator: MuJoCo integrator name, ``"RK4"`` (default), ``"Euler"``,
            ``"implicit"`` or ``"implicitfast"``.
        min_mass: smallest mass [kg] of a moving link (MuJoCo refuses massless ones).
        min_inertia: smallest principal moment [kg m^2] of a moving link.
        joint_limits: enforce the URDF's joint limits (off by default, as in Pinocchio).
        damping: keep the URDF's ``<dynamics damping>`` (viscous, [N s/m] or
            [N m s/rad]), as MuJoCo reads it; ``False`` zeroes it (``pin.aba``'s dynamics).
        friction: keep the URDF's ``<dynamics friction>`` (MuJoCo's dry friction loss).

    Attributes:
        robot: the Robot.
        model, data: the ``mujoco.MjModel`` and ``mujoco.MjData``.
        qpos_index, dof_index: MuJoCo qpos / dof address of each coordinate (n,).
        adjusted_links: ``(link, added mass [kg], added moment [kg m^2])`` per link whose
            inertial was raised to MuJoCo's minimum.
        dropped_meshes: ``(link, file name)`` per mesh element left out.
    """

    def __init__(
        self,
        robot: Robot,
        timestep: float = 1e-3,
        *,
        integrator: str = "RK4",
        min_mass: float = 1e-12,
        min_inertia: float = 1e-14,
        joint_limits: bool = False,
        damping: bool = True,
        friction: bool = True,
    ) -> None:
        try:  # the mujoco module, imported when the first plant is built
            self.mj = mujoco = importlib.import_module("mujoco")
        except ImportError as exc:
            raise SimulationError(
                "the MuJoCo engine needs the mujoco package, which is not installed: "
                "pip install pidpbc_pin[mujoco]"
            ) from exc
        integrators = ("RK4", "Euler", "implicit", "implicitfast")
        if integrator not in integrators:
            raise ConfigurationError(
                f"integrator must be one of {', '.join(integrators)}, got {integrator!r}"
            )
        timestep = validation.positive("timestep", timestep, unit="[s]")
        min_mass = validation.positive("min_mass", min_mass, unit="[kg]")
        min_inertia = validation.positive("min_inertia", min_inertia, unit="[kg m^2]")
        self.robot = robot
        xml, adjusted, dropped = _prepare_urdf(robot, min_mass, min_inertia, joint_limits)
        self.adjusted_links, self.dropped_meshes = tuple(adjusted), tuple(dropped)
        try:
            self.model = m = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            msg = " ".join(str(exc).split())
            found = re.search(r"Element name '([^']*)'", msg)
            bad = found.group(1) if found else None
            raise URDFError(f"MuJoCo rejected the URDF: {msg}", robot.source, link=bad) from exc
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.coordinate_names]
        for name, jid in zip(robot.coordinate_names, ids, strict=True):
            if jid < 0:
                raise URDFError(
                    f"joint {name!r} is missing from the MuJoCo model", robot.source, joint=name
                )
        if m.nq != robot.n or m.nv != robot.n:
            raise URDFError(
                f"the MuJoCo model has nq = {m.nq}, nv = {m.nv}; the robot has n = {robot.n} "
                f"one-DOF joints {robot.coordinate_names}",
                robot.source,
            )
        self.qpos_index = np.array(m.jnt_qposadr[ids], dtype=np.intp)
        self.dof_index = np.array(m.jnt_dofadr[ids], dtype=np.intp)
        m.opt.timestep = timestep
        m.opt.integrator = getattr(mujoco.mjtIntegrator, "mjINT_" + integrator.upper())
        m.opt.gravity[:] = np.asarray(robot.gravity, dtype=float)
        off = mujoco.mjtDisableBit
        m.opt.disableflags |= int(off.mjDSBL_CONTACT) | int(off.mjDSBL_AUTORESET)
        m.opt.disableflags |= 0 if joint_limits else int(off.mjDSBL_LIMIT)
        for name, spring in getattr(robot, "springs", {}).items():
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            m.jnt_stiffness[jid] = spring.stiffness
            m.qpos_spring[m.jnt_qposadr[jid]] = spring.rest
        if not damping:
            m.dof_damping[:] = 0.0
        if not friction:
            m.dof_frictionloss[:] = 0.0
        self.data = mujoco.MjData(m)
        #: MuJoCo dof indices of the actuated coordinates, in the paper's order
        self.actuated_dof = self.dof_index[robot.s :]
        self._full = np.zeros((m.nv, m.nv))
        self.reset(np.zeros(robot.n))

    def __repr__(self) -> str:
        return (
            f"MujocoPlant({self.robot.name!r}, timestep={self.timestep:g} s, "
            f"coordinates={list(self.robot.coordinate_names)})"
        )

    @property
    def timestep(self) -> float:
        """MuJoCo's physics step h [s]."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time since the last :meth:`reset` [s]."""
        return float(self.data.time)

    @property
    def q(self) -> FloatArray:
        """Configuration (n,) in the order ``robot.coordinate_names`` [m] or [rad]."""
        return self.data.qpos[self.qpos_index]

    @property
    def v(self) -> FloatArray:
        """Velocity (n,) [m/s] or [rad/s]."""
        return self.data.qvel[self.dof_index]

    def state(self) -> tuple[FloatArray, FloatArray]:
        """(q, v), each (n,), in the paper's order."""
        return self.q, self.v

    def reset(self, q: ArrayLike, v: ArrayLike | None = None) -> None:
        """Set the state to (q, v) (v = 0 by default), time 0, no applied force."""
        q, v = self._state(q, v)
        self.mj.mj_resetData(self.model, self.data)
        self._at(q, v)

    def set_torque(self, tau: ArrayLike) -> None:
        """Apply the actuated forces tau (m,) [N] or [N m] as generalised forces."""
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self.actuated_dof] = tau

    def step(self, tau: ArrayLike, dt: float | None = None) -> None:
        """Advance by dt [s] (default one physics step) with tau (m,) held constant.

        dt must be a whole number of physics steps (``timestep``).
        """
        tau = self._torque(tau)
        k = 1 if dt is None else self.steps_for(dt)
        self.set_torque(tau)
        self.mj.mj_step(self.model, self.data, k)

    def steps_for(self, dt: float) -> int:
        """Number of physics steps in dt [s]; ConfigurationError unless a whole number."""
        h = self.timestep
        dt = validation.positive("dt", dt, unit="[s]")
        k = round(dt / h)
        if k < 1 or abs(k * h - dt) > 1e-9 * dt:
            raise ConfigurationError(
                f"dt = {dt!r} s is not a whole number of physics steps of {h!r} s"
            )
        return int(k)

    # ------------------------------------------------------------------ dynamics terms
    def _state(self, q: ArrayLike, v: ArrayLike | None) -> tuple[FloatArray, FloatArray]:
        """(q, v) checked, v = 0 by default."""
        names = self.robot.coordinate_names
        q = _vector("q", q, names)
        return q, np.zeros(q.size) if v is None else _vector("v", v, names)

    def _torque(self, tau: ArrayLike) -> FloatArray:
        return _vector("tau", tau, self.robot.actuated_joints)

    def _at(self, q: ArrayLike, v: ArrayLike | None, tau: ArrayLike | None = None) -> None:
        """The data at (q, v) under tau (default 0), checked, forward dynamics computed."""
        self.data.qpos[self.qpos_index], self.data.qvel[self.dof_index] = self._state(q, v)
        self.set_torque(np.zeros(self.robot.m) if tau is None else self._torque(tau))
        self.mj.mj_forward(self.model, self.data)

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """MuJoCo's M(q) (n, n) in the paper's order (``mj_fullM``); changes ``data``."""
        self._at(q, None)
        self.mj.mj_fullM(self.model, self.data, self._full)
        return self._full[np.ix_(self.dof_index, self.dof_index)]  # a copy

    def bias_forces(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """:math:`C(q,\\dot q)\\dot q + \\nabla V(q)` (n,): MuJoCo's ``qfrc_bias`` (Coriolis,
        centrifugal, gravity) minus its joint-spring force ``qfrc_spring`` (URDF damping, a
        separate force ``qfrc_damper``, is not part of it)."""
        self._at(q, v)
        return (self.data.qfrc_bias - self.data.qfrc_spring)[self.dof_index]

    def forward_dynamics(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> FloatArray:
        """:math:`\\ddot q` (n,) with actuated forces tau (m,), MuJoCo's ``qacc``."""
        self._at(q, v, tau)
        return self.data.qacc[self.dof_index].copy()


def _vector(name: str, x: ArrayLike, names: Sequence[str]) -> FloatArray:
    """:func:`pidpbc_pin.validation.vector` of one entry per name (a number for a single
    one)."""
    one = np.ndim(x) == 0 and len(names) == 1
    return validation.vector(name, np.reshape(x, 1) if one else x, len(names), names=names)


# ---------------------------------------------------------------------------- the loop
class _MujocoRun:
    """The sampled-data loop of the engine's :class:`ClosedLoop` with MuJoCo as the plant.

    The controller side (measurement noise, ``sampled_update`` or the held-rate rule, set
    point switches, records) is the Pinocchio engine's own; only the motion between two
    instants comes from ``mj_step``. The physics steps are those of the Pinocchio engine's
    fixed-step integration (:func:`~pidpbc_pin.simulation.sampled.run_sampled`): each
    interval of length L between consecutive instants among the ticks :math:`t_k = kT`,
    the set-point times and ``t_final`` is cut into :math:`N = \\lceil L / h \\rceil`
    equal steps of :math:`L / N`. On a whole tick these are ``substeps`` steps of h; only
    an interval that ends off the tick grid (the last one before a ``t_final`` or a
    set-point time that is not a multiple of T) has shortened steps, for which
    ``opt.timestep`` is set and then restored. The ticks stay at :math:`kT` whatever
    ``t_final`` is: the law's period T is not changed, the torque of the last tick is held
    to ``t_final``. An output time inside a step is read from one MuJoCo step of the
    partial length from the step's start, made on a copy of MuJoCo's data (the run itself
    does not depend on its output times).
    """

    def __init__(
        self, loop: ClosedLoop, plant: MujocoPlant, report: Callable[[float], None] | None
    ) -> None:
        self.loop, self.plant, self.report = loop, plant, report
        self.ticker = _Ticker(loop)
        self.h = plant.timestep
        self.i = 0  # MuJoCo steps taken (those of the run and the partial ones of samples)
        self.qdd: list[FloatArray] = []
        p = loop.plant  # the engine's Plant: saturation and disturbance
        self.d_fun, self.d_const = p.disturbance_function, p.disturbance_constant
        self.applied = np.zeros(loop.m)
        self.scratch = plant.mj.MjData(plant.model)  # where a sample inside a step is made

    def tick(self, t: float, x: FloatArray) -> None:
        """The engine's tick, then qfrc_applied = sat(held tau) (+ a constant disturbance)."""
        self.ticker.tick(t, x)
        loop, plant = self.loop, self.plant
        tau = loop.plant.saturate(loop.held_tau)
        self.applied = tau if self.d_const is None else tau + self.d_const
        plant.data.qfrc_applied[plant.actuated_dof] = self.applied

    def steps(self, d: mujoco.MjData, ta: float, length: float) -> None:
        """One MuJoCo step of ``length`` [s] on ``d`` from time ``ta`` [s]; a time-varying
        disturbance is held over it at its midpoint value."""
        plant = self.plant
        if self.d_fun is not None:
            extra = np.asarray(self.d_fun(ta + 0.5 * length), dtype=float)
            d.qfrc_applied[plant.actuated_dof] = self.applied + extra
        if length != self.h:  # a shortened step (pybind attribute writes cost per step)
            plant.model.opt.timestep = length
        plant.mj.mj_step(plant.model, d)
        plant.model.opt.timestep = self.h
        self.i += 1

    def read(self, d: mujoco.MjData, t: float, x: FloatArray) -> None:
        """The MuJoCo state of ``d`` at t [s] into x[:2n] (paper's order), checked for NaN
        and divergence (the controller's stop margin is checked by the engine's ticker, at
        the ticks where the law is evaluated)."""
        plant, n, bound = self.plant, self.loop.n, self.loop.opts.max_state_norm
        xs = x[: 2 * n]
        xs[:n] = d.qpos[plant.qpos_index]
        xs[n:] = d.qvel[plant.dof_index]
        if not float(xs @ xs) < bound * bound:  # cheap test first; NaN fails it too
            if not np.all(np.isfinite(xs)):
                raise NonFinite(t, x.copy(), "the MuJoCo state")
            if self.loop.norm_event(t, x) <= 0.0:
                raise NonFinite(t, x.copy(), "", "diverged")

    def integrate(
        self, t0: float, x: FloatArray, t1: float, t_out: FloatArray
    ) -> tuple[None, FloatArray]:
        """From t0 to t1 [s] (consecutive instants), recording the samples ``t_out`` in
        (t0, t1); x is the loop's state, read and checked at t1."""
        n_steps = max(1, math.ceil((t1 - t0) / self.h - 1e-9))
        length = (t1 - t0) / n_steps
        if abs(length - self.h) <= 1e-9 * self.h:
            length = self.h  # a whole tick: MuJoCo's own step (no rounding of timestep)
        d, times, k = self.plant.data, t_out.tolist(), 0
        for j in range(n_steps):
            # the samples in the step [t0 + j L, t0 + (j + 1) L) (the last to t1)
            ta = t0 + j * length
            tb = t0 + (j + 1) * length if j < n_steps - 1 else math.inf
            while k < len(times) and times[k] < tb:
                self.sample(d, ta, times[k], x.copy())
                k += 1
            self.steps(d, ta, length)
        self.read(d, t1, x)
        if self.report is not None:
            self.report(t1)
        return None, x

    def sample(self, d: mujoco.MjData, ta: float, ts: float, x: FloatArray) -> None:
        """Record the state at ts [s] in the step of ``d`` that starts at ta: ``d``'s own at
        ta, else one MuJoCo step of the partial length ts - ta from the step's start, made
        on a copy of ``d`` (``mj_copyData``), so that the run goes on from ``d`` as it was."""
        if ts != ta:
            plant, d_ts = self.plant, self.scratch
            plant.mj.mj_copyData(d_ts, plant.model, d)
            self.steps(d_ts, ta, ts - ta)
            d = d_ts
        self.read(d, ts, x)
        self.record(ts, x, d)

    def record(self, t: float, x: FloatArray, d: mujoco.MjData | None = None) -> None:
        """Keep the sample (t, x), with MuJoCo's qacc (of ``d``, default the run's data)
        under the force applied in its step."""
        plant = self.plant
        d = plant.data if d is None else d
        plant.mj.mj_forward(plant.model, d)  # qacc under the applied force
        self.loop.record(t, x)
        self.qdd.append(d.qacc[plant.dof_index].copy())


def run_mujoco(o: Options) -> Trajectory:
    """``simulate(..., engine="mujoco")``: the sampled-data closed loop on MuJoCo.

    ``o`` are the engine's validated options (:class:`~pidpbc_pin.simulation.options.Options`).
    The controller runs as in the Pinocchio engine's sampled-data mode (same ticks, same
    state update, measurement noise, set-point switches, saturation and records); between
    instants MuJoCo integrates the plant's URDF with RK4 at the physics step
    :math:`h = T / \\lceil T / \\mathrm{max\\_step} \\rceil` (h = T by default).

    **Any time grid.** ``t_final``, the output times (``t_eval`` or ``n_out``) and the
    set-point times need not be multiples of h or T:

    - the ticks stay at :math:`t_k = kT` (the law's period is never changed); an interval
      of length L between consecutive instants (ticks, set-point times, ``t_final``) is
      integrated in :math:`\\lceil L/h \\rceil` equal steps (``opt.timestep`` set for
      the shortened steps of an interval ending off the tick grid, then restored), so
      the run ends at ``t_final`` exactly, with the last tick's torque held to it. These
      are the Pinocchio engine's own fixed steps (the same partition when its step
      ``min(T, max_step, 1 ms)`` equals h);
    - an output time :math:`t_s` inside a step :math:`[t_j, t_j + h_j]` is not
      interpolated: it is the state of one RK4 step of the partial length
      :math:`t_s - t_j` from the step's start, as the Pinocchio engine's samples are. Its error
      is that of the run, :math:`O(h^4)` (the global RK4 error at :math:`t_j` plus a
      local :math:`O(h^5)`), not an interpolation error; it costs one RK4 step a sample,
      made on a copy of the data (``mj_copyData``), so the run does not depend on its
      output times.

    A time-varying disturbance is held over each physics step at its value at the step's
    midpoint (an O(h^2) error: MuJoCo's applied force is constant within a step). The
    URDF's damping follows ``damping``; its dry friction is left out (the Pinocchio engine
    has none). ``qdd`` is MuJoCo's acceleration; ``method``, ``rtol``, ``atol``,
    ``max_steps`` do not apply. Divergence and NaN are detected at the output times and at
    the ends of tick intervals, the controller's stop margin at the ticks (as the
    Pinocchio engine's sampled-data mode does).

    Raises:
        ConfigurationError: no ``control_period`` (MuJoCo steps a sampled-data loop) or
            ``record_dissipation``.
    """
    if o.period <= 0.0:
        raise ConfigurationError(
            "engine='mujoco' closes the loop at a fixed control period: pass "
            "feedback=Feedback(control_period=T) with T [s] (e.g. 1e-3)"
        )
    if o.record_dissipation:
        raise ConfigurationError(
            "record_dissipation (Solver) is not available with engine='mujoco'"
        )
    check_initial_law(o)
    substeps = max(1, math.ceil(o.period / o.max_step - 1e-9))
    plant = MujocoPlant(o.plant, timestep=o.period / substeps, damping=o.damping, friction=False)
    plant.reset(o.q0, o.v0)
    # MuJoCo integrates no auxiliary quadrature (PID-PBC's V_N along the motion): the
    # diagnostics fall back to the controller's own V_N(q_u) per sample
    loop = ClosedLoop(o, auxiliary=False)
    run = _MujocoRun(loop, plant, progress_reporter(o))
    status, message, wall = run_loop(
        loop, lambda: march(loop, run.tick, run.record, run.integrate)[0], run.record
    )
    # the engine's Trajectory of the run, with MuJoCo's qdd, engine and nfev
    qdd = np.array(run.qdd, dtype=float).reshape(-1, loop.n)
    traj = assemble(loop, status, message, wall, qdd)
    traj.engine = "mujoco"
    stages = 4 if plant.model.opt.integrator == plant.mj.mjtIntegrator.mjINT_RK4 else 1
    traj.nfev = stages * run.i
    return traj


def simulate_mujoco(
    ctrl: Controller,
    q0: ArrayLike,
    v0: ArrayLike | None = None,
    t_final: float = 10.0,
    setpoints: Iterable[tuple[float, ArrayLike]] | None = (),
    *,
    control_period: float = 1e-3,
    substeps: int = 1,
    **options: Any,
) -> Trajectory:
    """Closed loop of a protocol controller and the robot's URDF simulated by MuJoCo.

    ``simulate(ctrl, q0, v0, t_final, setpoints, engine="mujoco",
    feedback=Feedback(control_period=T, ...), solver=Solver(max_step=T / substeps, ...),
    **options)``: at every tick :math:`t_k = kT` the controller
    measures :math:`(q, \\dot q)(t_k)`, advances its state by the Pinocchio engine's rule
    (``sampled_update``; PID-PBC: Tustin, :math:`z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1}
    + y_{d,k})`) and computes :math:`\\tau_k`, held over :math:`[t_k, t_{k+1})` (zero-order
    hold) while MuJoCo integrates eq. (1) [lagr] with RK4, ``substeps`` physics steps of
    :math:`h = T/\\mathrm{substeps}` per tick (see :func:`run_mujoco`).

    Args:
        ctrl: a controller of the engine's protocol (a :class:`~pidpbc_pin.PIDPBC`, ...).
        q0, v0: initial state (n,) [m]/[rad], [m/s]/[rad/s], order
            ``ctrl.robot.coordinate_names``; v0 = 0 by default.
        t_final: final time [s], any value (the last steps shortened to end on it; see
            :func:`run_mujoco`).
        setpoints: set-point changes ``[(t, q_star), ...]`` as in ``simulate``.
        control_period: T [s].
        substeps: physics steps per control period (an integer >= 1).
        options: any other keyword of :func:`~pidpbc_pin.simulate` (``plant``, ``seed``,
            ``torque_limits``, ``progress``, ``solver``, ``feedback``, ``physics``): the
            period and the step are set inside the ``Feedback`` and the ``Solver`` given.

    Returns:
        The :class:`~pidpbc_pin.simulation.Trajectory` (``engine == "mujoco"``).
    """
    substeps = validation.samples(substeps, "substeps")
    if given(options, "max_step") or given(options, "control_period") or "engine" in options:
        raise ConfigurationError(
            "simulate_mujoco sets max_step (control_period / substeps) and engine itself"
            " (and takes control_period as its own argument, not in a Feedback)"
        )
    T = validation.positive("control_period", control_period, unit="[s]")
    kw = set_field(set_field(options, "control_period", T), "max_step", T / substeps)
    return simulate(ctrl, q0, v0, t_final, setpoints, engine="mujoco", **kw)


#: ``simulate(..., engine="mujoco")`` runs here (MuJoCo itself is imported on the first run).
ENGINES["mujoco"] = run_mujoco
