"""MuJoCo as a second physics engine: the robot's own URDF simulated by MuJoCo.

:class:`MujocoPlant` loads the URDF a :class:`~pidpbc_pin.Robot` was built from into
MuJoCo (``mujoco.MjModel.from_xml_string`` with a ``<mujoco><compiler/></mujoco>`` block)
and exposes its state in the paper's coordinate order q = (q_u, q_a).
:func:`simulate_mujoco` closes the loop with any controller of the engine's protocol
(:class:`~pidpbc_pin.simulation.protocol.Controller`) as a digital controller would: the
torque is computed at the control ticks :math:`t_k = kT`, held over the tick (zero-order
hold) and MuJoCo integrates the motion with its fixed-step RK4 integrator, ``substeps``
physics steps per tick.

What the MuJoCo model keeps and drops, so that it is the same mechanism as Pinocchio's
(eq. lagr: :math:`M(q)\\ddot q + C(q,\\dot q)\\dot q + \\nabla V(q) = G\\tau`):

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
  friction>`` is kept as MuJoCo reads it, since the URDF asks for it (``pin.aba`` ignores
  it: ``urdf_damping=False`` gives the same undamped mechanism);
- **continuous joints** are MuJoCo hinges (an angle, as the library's minimal coordinates);
- **meshes**: ``package://`` and relative file names are resolved against the Robot's
  package directories and the URDF's folder; a visual or collision element whose mesh is
  missing or in a format MuJoCo does not read is dropped with a warning (geometry never
  touches the dynamics here).

MuJoCo is an optional dependency: ``pip install pidpbc_pin[mujoco]``. Importing
:mod:`pidpbc_pin` never imports it; this module imports it on first use.
"""

from __future__ import annotations

import math
import os
import re
import time
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigurationError, GainError, PidPbcError, SimulationError, URDFError

__all__ = ["MeshWarning", "MujocoPlant", "controller_tick", "simulate_mujoco"]

#: Mesh formats MuJoCo decodes.
_MESH_FORMATS = (".stl", ".obj", ".msh")
_COMPILER = (
    '<compiler angle="radian" discardvisual="false" fusestatic="false" '
    'inertiafromgeom="false" strippath="false" balanceinertia="false"/>'
)


class MeshWarning(UserWarning):
    """A visual or collision mesh of the URDF could not be given to MuJoCo and was dropped."""


def _import_mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise SimulationError(
            "the MuJoCo engine needs the mujoco package, which is not installed: "
            "pip install pidpbc_pin[mujoco]"
        ) from exc
    return mujoco


# ---------------------------------------------------------------------------- URDF -> MJCF
@dataclass(frozen=True)
class _Prepared:
    xml: str
    adjusted: tuple[tuple[str, float, float], ...]  # (link, added mass, added moment)
    dropped: tuple[tuple[str, str], ...]  # (link, mesh file name)


def _resolve_mesh(filename: str, dirs: tuple[str, ...]) -> str | None:
    """Absolute path of a URDF mesh reference, or None when no such file exists."""
    name = filename
    if name.startswith("file://"):
        name = name[len("file://"):]
    candidates: list[str] = []
    if name.startswith("package://"):
        rest = name[len("package://"):]
        tail = rest.split("/", 1)[1] if "/" in rest else rest
        for d in dirs:
            candidates += [os.path.join(d, rest), os.path.join(d, tail)]
    elif os.path.isabs(name):
        candidates.append(name)
    else:
        candidates += [os.path.join(d, name) for d in dirs]
    for c in candidates:
        if os.path.isfile(c):
            return os.path.abspath(c)
    return None


def _inertia_tensor(el: ET.Element) -> np.ndarray:
    g = {k: float(el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array([[g["ixx"], g["ixy"], g["ixz"]],
                     [g["ixy"], g["iyy"], g["iyz"]],
                     [g["ixz"], g["iyz"], g["izz"]]])


def _floor_inertial(link: ET.Element, min_mass: float, min_inertia: float
                    ) -> tuple[float, float] | None:
    """Raise the mass to min_mass and the smallest principal moment to min_inertia.

    The tensor gets :math:`(\\delta - \\lambda_{min})\\mathbb 1` added (same principal axes,
    triangle inequality kept). Returns (added mass [kg], added moment [kg m^2]) or None.
    """
    inertial = link.find("inertial")
    if inertial is None:
        inertial = ET.SubElement(link, "inertial")
    mass_el = inertial.find("mass")
    if mass_el is None:
        mass_el = ET.SubElement(inertial, "mass", value="0")
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        inertia_el = ET.SubElement(inertial, "inertia")
        for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            inertia_el.set(k, "0")
    mass = float(mass_el.get("value", "0"))
    lam = float(np.linalg.eigvalsh(_inertia_tensor(inertia_el))[0])
    dm = max(min_mass - mass, 0.0)
    di = max(min_inertia - lam, 0.0)
    if dm == 0.0 and di == 0.0:
        return None
    mass_el.set("value", repr(mass + dm))
    for k in ("ixx", "iyy", "izz"):
        inertia_el.set(k, repr(float(inertia_el.get(k, "0")) + di))
    return dm, di


def _drop_missing_meshes(root: ET.Element, dirs: tuple[str, ...]) -> list[tuple[str, str]]:
    dropped = []
    for link in root.iter("link"):
        for kind in ("visual", "collision"):
            for elem in list(link.findall(kind)):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                fname = mesh.get("filename", "")
                path = _resolve_mesh(fname, dirs)
                if path is not None and os.path.splitext(path)[1].lower() in _MESH_FORMATS:
                    mesh.set("filename", path)
                    continue
                link.remove(elem)
                dropped.append((link.get("name", "?"), fname))
    return dropped


def _prepare_urdf(robot: Any, min_mass: float, min_inertia: float, limits: bool) -> _Prepared:
    """The Robot's URDF with MuJoCo's compiler block, floored inertials, resolved meshes
    (and without joint ranges unless ``limits``)."""
    xml = robot.urdf_xml
    if xml is None:
        raise URDFError(
            "this robot was not built from a URDF (Robot.urdf_xml is None): MuJoCo needs the "
            "URDF text; build it with Robot.from_urdf or pidpbc_pin.load_model",
            getattr(robot, "source", None),
        )
    root = ET.fromstring(xml.encode("utf-8") if isinstance(xml, str) else xml)
    for old in root.findall("mujoco"):
        root.remove(old)
    moving = {
        j.find("child").get("link")  # type: ignore[union-attr]
        for j in root.iter("joint")
        if j.get("type", "fixed") != "fixed" and j.find("child") is not None
    }
    adjusted = []
    for link in root.iter("link"):
        name = link.get("name", "?")
        if name in moving:
            added = _floor_inertial(link, min_mass, min_inertia)
            if added is not None:
                adjusted.append((name, *added))
    dropped = _drop_missing_meshes(root, tuple(getattr(robot, "_package_dirs", ())))
    if not limits:  # unlimited joints, as Pinocchio's dynamics (and no MuJoCo range warnings)
        for lim in root.iter("limit"):
            lim.attrib.pop("lower", None)
            lim.attrib.pop("upper", None)
    block = ET.fromstring(f"<mujoco>{_COMPILER}</mujoco>")
    root.insert(0, block)
    return _Prepared(ET.tostring(root, encoding="unicode"), tuple(adjusted), tuple(dropped))


def _compile(mujoco: Any, prepared: _Prepared, source: str | None) -> Any:
    try:
        return mujoco.MjModel.from_xml_string(prepared.xml)
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        found = re.search(r"Element name '([^']*)'", msg)
        raise URDFError(
            f"MuJoCo rejected the URDF: {msg}", source,
            link=found.group(1) if found else None,
        ) from exc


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
        urdf_damping: keep the URDF's ``<dynamics damping friction>`` (viscous damping
            [N s/m] or [N m s/rad] and dry friction loss), as MuJoCo reads them; with
            ``False`` both are zeroed, the Pinocchio model's ``pin.aba`` dynamics.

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
        robot: Any,
        timestep: float = 1e-3,
        *,
        integrator: str = "RK4",
        min_mass: float = 1e-12,
        min_inertia: float = 1e-14,
        joint_limits: bool = False,
        urdf_damping: bool = True,
    ) -> None:
        mujoco = _import_mujoco()
        self._mj = mujoco
        integrators = {"RK4": mujoco.mjtIntegrator.mjINT_RK4,
                       "Euler": mujoco.mjtIntegrator.mjINT_EULER,
                       "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
                       "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
        if integrator not in integrators:
            raise ConfigurationError(
                f"integrator must be one of {', '.join(integrators)}, got {integrator!r}"
            )
        timestep = _positive(timestep, "timestep [s]")
        _positive(min_mass, "min_mass [kg]")
        _positive(min_inertia, "min_inertia [kg m^2]")
        self.robot = robot
        prepared = _prepare_urdf(robot, float(min_mass), float(min_inertia), joint_limits)
        for link, fname in prepared.dropped:
            warnings.warn(
                f"link {link!r}: mesh {fname!r} not found or not a format MuJoCo reads "
                f"({', '.join(_MESH_FORMATS)}); its geometry is left out of the MuJoCo model "
                "(the dynamics do not depend on it)",
                MeshWarning,
                stacklevel=2,
            )
        self.adjusted_links = prepared.adjusted
        self.dropped_meshes = prepared.dropped
        self.model = m = _compile(mujoco, prepared, getattr(robot, "source", None))
        self._map_joints()
        m.opt.timestep = timestep
        m.opt.integrator = integrators[integrator]
        m.opt.gravity[:] = np.asarray(robot.gravity, dtype=float)
        off = mujoco.mjtDisableBit
        flags = int(off.mjDSBL_CONTACT) | int(off.mjDSBL_AUTORESET)
        if not joint_limits:
            flags |= int(off.mjDSBL_LIMIT)
        m.opt.disableflags |= flags
        for name, spring in getattr(robot, "springs", {}).items():
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            m.jnt_stiffness[jid] = spring.stiffness
            m.qpos_spring[m.jnt_qposadr[jid]] = spring.rest
        if not urdf_damping:
            m.dof_damping[:] = 0.0
            m.dof_frictionloss[:] = 0.0
        self.data = mujoco.MjData(m)
        self._act = self.dof_index[robot.s:]
        self._full = np.zeros((m.nv, m.nv))
        self.reset(np.zeros(robot.n))

    def _map_joints(self) -> None:
        mj, m, robot = self._mj, self.model, self.robot
        qadr, dadr = [], []
        for name in robot.coordinate_names:
            jid = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise URDFError(f"joint {name!r} is missing from the MuJoCo model",
                                getattr(robot, "source", None), joint=name)
            qadr.append(int(m.jnt_qposadr[jid]))
            dadr.append(int(m.jnt_dofadr[jid]))
        if m.nq != robot.n or m.nv != robot.n:
            raise URDFError(
                f"the MuJoCo model has nq = {m.nq}, nv = {m.nv}; the robot has n = {robot.n} "
                f"one-DOF joints {robot.coordinate_names}", getattr(robot, "source", None))
        self.qpos_index = np.array(qadr, dtype=np.intp)
        self.dof_index = np.array(dadr, dtype=np.intp)

    def __repr__(self) -> str:
        return (f"MujocoPlant({self.robot.name!r}, timestep={self.timestep:g} s, "
                f"coordinates={list(self.robot.coordinate_names)})")

    @property
    def timestep(self) -> float:
        """MuJoCo's physics step h [s]."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time since the last :meth:`reset` [s]."""
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Configuration (n,) in the order ``robot.coordinate_names`` [m] or [rad]."""
        return self.data.qpos[self.qpos_index]

    @property
    def v(self) -> np.ndarray:
        """Velocity (n,) [m/s] or [rad/s]."""
        return self.data.qvel[self.dof_index]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v), each (n,), in the paper's order."""
        return self.q, self.v

    def reset(self, q: Any, v: Any = None) -> None:
        """Set the state to (q, v) (v = 0 by default), time 0, no applied force."""
        n = self.robot.n
        q = _vector(q, n, "q", self.robot.coordinate_names)
        v = np.zeros(n) if v is None else _vector(v, n, "v", self.robot.coordinate_names)
        mj, d = self._mj, self.data
        mj.mj_resetData(self.model, d)
        d.qpos[self.qpos_index] = q
        d.qvel[self.dof_index] = v
        mj.mj_forward(self.model, d)

    def set_torque(self, tau: Any) -> None:
        """Apply the actuated forces tau (m,) [N] or [N m] as generalised forces."""
        d = self.data
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self._act] = tau

    def step(self, tau: Any, dt: float | None = None) -> None:
        """Advance by dt [s] (default one physics step) with tau (m,) held constant.

        dt must be a whole number of physics steps (``timestep``).
        """
        tau = _vector(tau, self.robot.m, "tau", self.robot.actuated_joints)
        k = 1 if dt is None else self.steps_for(dt)
        self.set_torque(tau)
        self._mj.mj_step(self.model, self.data, k)

    def steps_for(self, dt: float) -> int:
        """Number of physics steps in dt [s]; ConfigurationError unless a whole number."""
        h = self.timestep
        dt = _positive(dt, "dt [s]")
        k = round(dt / h)
        if k < 1 or abs(k * h - dt) > 1e-9 * dt:
            raise ConfigurationError(
                f"dt = {dt!r} s is not a whole number of physics steps of {h!r} s"
            )
        return int(k)

    # ------------------------------------------------------------------ dynamics terms
    def _at(self, q: Any, v: Any, tau: Any = None) -> None:
        n = self.robot.n
        d = self.data
        d.qpos[self.qpos_index] = _vector(q, n, "q", self.robot.coordinate_names)
        d.qvel[self.dof_index] = (np.zeros(n) if v is None
                                  else _vector(v, n, "v", self.robot.coordinate_names))
        self.set_torque(np.zeros(self.robot.m) if tau is None else tau)
        self._mj.mj_forward(self.model, d)

    def mass_matrix(self, q: Any) -> np.ndarray:
        """MuJoCo's M(q) (n, n) in the paper's order (``mj_fullM``); changes ``data``."""
        self._at(q, None)
        self._mj.mj_fullM(self.model, self.data, self._full)
        idx = self.dof_index
        return self._full[np.ix_(idx, idx)].copy()

    def bias_forces(self, q: Any, v: Any) -> np.ndarray:
        """:math:`C(q,\\dot q)\\dot q + \\nabla V(q)` (n,): MuJoCo's ``qfrc_bias`` (Coriolis,
        centrifugal, gravity) minus its joint-spring force ``qfrc_spring`` (URDF damping, a
        separate force ``qfrc_damper``, is not part of it)."""
        self._at(q, v)
        d = self.data
        return (d.qfrc_bias - d.qfrc_spring)[self.dof_index].copy()

    def forward_dynamics(self, q: Any, v: Any, tau: Any) -> np.ndarray:
        """:math:`\\ddot q` (n,) with actuated forces tau (m,), MuJoCo's ``qacc``."""
        self._at(q, v, _vector(tau, self.robot.m, "tau", self.robot.actuated_joints))
        return self.data.qacc[self.dof_index].copy()


def _positive(x: Any, what: str) -> float:
    try:
        val = float(x)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{what} must be a number, got {x!r}") from exc
    if not (math.isfinite(val) and val > 0):
        raise ConfigurationError(f"{what} must be finite and > 0, got {x!r}")
    return val


def _vector(x: Any, size: int, what: str, names: Any = ()) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.shape != (size,):
        raise ConfigurationError(
            f"{what} has shape {arr.shape}; expected ({size},) (coordinates {tuple(names)})"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{what} has non-finite entries (NaN or inf): {arr}")
    return arr


# ---------------------------------------------------------------------------- the loop
def controller_tick(
    ctrl: Any,
    q: np.ndarray,
    v: np.ndarray,
    xi: np.ndarray,
    rate: np.ndarray | None,
    T: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One tick of a sampled-data controller: advance its state, then compute the torque.

    With :math:`r_{k-1} = \\dot\\xi(q_{k-1}, \\dot q_{k-1}, \\xi_{k-1})` the rate of the
    previous tick, the state is advanced by the trapezoidal rule with Heun's predictor,

    .. math::

        \\tilde\\xi = \\xi_{k-1} + T r_{k-1}, \\qquad
        \\xi_k = \\xi_{k-1} + \\tfrac T2\\,\\big(r_{k-1} + \\dot\\xi(q_k, \\dot q_k,
        \\tilde\\xi)\\big), \\qquad \\tau_k = \\tau(q_k, \\dot q_k, \\xi_k),

    which for rates that do not depend on :math:`\\xi` (PID-PBC's integrator,
    :math:`\\dot z_1 = y_d`, eq. pidcon1) is exactly the Pinocchio engine's Tustin update
    :math:`z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} + y_{d,k})`. At the first tick
    (``rate is None``) the state is kept.

    Args:
        ctrl: a controller of the engine's protocol.
        q, v: measured state at :math:`t_k` (n,).
        xi: controller state of the previous tick (state_size,).
        rate: :math:`r_{k-1}` (state_size,), or None at the first tick.
        T: control period [s].

    Returns:
        (tau_k (m,), xi_k (state_size,), r_k (state_size,)), where :math:`r_k =
        \\dot\\xi(q_k, \\dot q_k, \\xi_k)` is the ``rate`` of the next tick.
    """
    if rate is not None and xi.size:
        _, r_pred = ctrl.control(q, v, xi + T * rate)
        xi = xi + 0.5 * T * (rate + np.asarray(r_pred, dtype=float))
    tau, r_k = ctrl.control(q, v, xi)
    return np.asarray(tau, dtype=float), xi, np.asarray(r_k, dtype=float)


@dataclass
class _Record:
    """Samples of the closed loop at output ticks (lists of rows)."""

    t: list[float]
    q: list[np.ndarray]
    v: list[np.ndarray]
    qdd: list[np.ndarray]
    tau: list[np.ndarray]
    xi: list[np.ndarray]

    def add(self, t: float, plant: MujocoPlant, tau: np.ndarray, xi: np.ndarray) -> None:
        d = plant.data
        plant._mj.mj_forward(plant.model, d)  # qacc at this state with tau applied
        self.t.append(t)
        self.q.append(d.qpos[plant.qpos_index].copy())
        self.v.append(d.qvel[plant.dof_index].copy())
        self.qdd.append(d.qacc[plant.dof_index].copy())
        self.tau.append(np.array(tau, dtype=float))
        self.xi.append(np.array(xi, dtype=float))


def _stop_reason(q: np.ndarray, v: np.ndarray, xi: np.ndarray, bound: float,
                 margin: Any, status: str) -> tuple[str, str] | None:
    """Why the run stops at this tick, or None. ``margin`` is ctrl.stop_margin or None."""
    if not float(q @ q + v @ v) < bound * bound:  # cheap test first: NaN fails it too
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return "nan", "the MuJoCo state became NaN or inf"
        if max(float(np.max(np.abs(q))), float(np.max(np.abs(v)))) >= bound:
            return "diverged", f"the state diverged: max(|q|, |v|) reached {bound:g}"
    if margin is not None and not float(margin(q, v, xi)) > 0.0:
        return status, "the controller's stop condition (stop_margin <= 0)"
    return None


def _loop(ctrl: Any, plant: MujocoPlant, xi: np.ndarray, T: float, ticks: int,
          out: np.ndarray, bound: float) -> tuple[_Record, str, str, float]:
    """Run ``ticks`` control ticks, recording at tick indices ``out``.

    Returns (record, status, reason of a stop, time of the stop or of the end [s]).
    """
    rec = _Record([], [], [], [], [], [])
    mj, m, d = plant._mj, plant.model, plant.data
    qi, di, act = plant.qpos_index, plant.dof_index, plant._act
    k_sub = plant.steps_for(T)
    rate: np.ndarray | None = None
    tau = np.zeros(plant.robot.m)
    j = 0
    status, why, k = "success", "", 0
    margin = getattr(ctrl, "stop_margin", None)
    stop_status = str(getattr(ctrl, "stop_status", "singular_gain"))
    for k in range(ticks + 1):
        q, v = d.qpos[qi], d.qvel[di]
        stop = _stop_reason(q, v, xi, bound, margin, stop_status)
        if stop is None and k < ticks:
            try:
                tau, xi, rate = controller_tick(ctrl, q, v, xi, rate, T)
            except (GainError, np.linalg.LinAlgError) as exc:
                stop = (stop_status, f"the control law ({exc})")
            except PidPbcError as exc:
                stop = ("nan", f"the controller ({exc})")
            else:
                if not (math.isfinite(float(tau @ tau)) or np.all(np.isfinite(tau))):
                    stop = ("nan", f"the controller's torque ({tau})")
                else:
                    d.qfrc_applied[act] = tau  # held over [t_k, t_k + T)
        if stop is not None:
            status, why = stop
            if np.all(np.isfinite(q)) and np.all(np.isfinite(v)):
                rec.add(k * T, plant, tau, xi)
            break
        if j < out.size and out[j] == k:
            rec.add(k * T, plant, tau, xi)
            j += 1
        if k < ticks:
            mj.mj_step(m, d, k_sub)
    return rec, status, why, k * T


def simulate_mujoco(
    ctrl: Any,
    q0: Any,
    v0: Any = None,
    t_final: float = 10.0,
    *,
    control_period: float = 1e-3,
    substeps: int = 1,
    n_out: int = 1001,
    plant: Any = None,
    max_state_norm: float = 1e4,
    diagnostics: bool = True,
) -> Any:
    """Closed loop of a protocol controller and the robot's URDF simulated by MuJoCo.

    At every tick :math:`t_k = kT` the controller measures :math:`(q, \\dot q)(t_k)`,
    advances its state (:func:`controller_tick`: trapezoidal rule, the Pinocchio engine's
    sampled-data update) and computes :math:`\\tau_k`, held constant over
    :math:`[t_k, t_{k+1})` (zero-order hold) while MuJoCo integrates eq. lagr with RK4,
    ``substeps`` physics steps of :math:`h = T/\\text{substeps}` per tick.

    The result is a :class:`~pidpbc_pin.simulate.Trajectory` sampled at ``n_out`` ticks
    :math:`t = kT` (the equally spaced times rounded to ticks), with the fields of the
    Pinocchio engine's sampled-data runs: ``tau`` and ``z1`` are the held values of the
    tick, ``qdd`` MuJoCo's acceleration under them. ``z1`` is the first m entries of the
    controller state (all of it for PID-PBC's exact derivative), ``z2`` the next m when
    the state has 2m entries; ``u``, ``y_d``, ``K``, ``H_d``, ``U`` come from the
    controller's ``input_u``, ``y_d``, ``nonlinear_gain``, ``lyapunov``, ``storage`` when
    it has them (PID-PBC) and ``diagnostics`` is true, NaN otherwise.

    Args:
        ctrl: a controller of the engine's protocol (``robot``, ``q_star``,
            ``state_size``, ``initial_state``, ``control``; optional ``stop_margin``).
        q0: initial configuration (n,) [m]/[rad], order ``ctrl.robot.coordinate_names``.
        v0: initial velocity (n,) [m/s]/[rad/s]; default zero.
        t_final: final time [s], a whole number of control periods.
        control_period: T [s].
        substeps: physics steps per control period (>= 1).
        n_out: number of output samples (>= 2), at most one per tick.
        plant: the Robot to move (default ``ctrl.robot``; same coordinates), or a ready
            :class:`MujocoPlant` whose timestep divides T.
        max_state_norm: bound on :math:`\\max(|q|_\\infty, |\\dot q|_\\infty)` that stops
            the run as ``"diverged"``.
        diagnostics: compute the controller's signals (``u``, ``y_d``, ``K``, ``H_d``, ``U``)
            at the samples.

    Returns:
        The :class:`~pidpbc_pin.simulate.Trajectory`; ``status`` is ``"success"``,
        ``"singular_gain"`` (the control law raised ``GainError`` or the stop margin fell
        to 0), ``"diverged"`` or ``"nan"``, and ``message`` names the time and state.

    Raises:
        ConfigurationError: shapes, non-finite values, T, t_final, substeps or n_out.
        SimulationError: mujoco not installed, or the plant's coordinates differ.
        URDFError: MuJoCo refuses the URDF (the message gives MuJoCo's reason).
    """
    robot = ctrl.robot
    names = tuple(robot.coordinate_names)
    q0 = _vector(q0, robot.n, "q0", names).copy()
    v0 = np.zeros(robot.n) if v0 is None else _vector(v0, robot.n, "v0", names).copy()
    T, ticks, out = _schedule(control_period, t_final, substeps, n_out)
    plant = _plant_for(plant, robot, T / int(substeps))
    xi = np.asarray(ctrl.initial_state(q0, v0), dtype=float).reshape(-1).copy()
    if xi.shape != (int(ctrl.state_size),):
        raise ConfigurationError(
            f"ctrl.initial_state returned shape {xi.shape}; expected ({ctrl.state_size},)"
        )
    plant.reset(q0, v0)
    wall0 = time.perf_counter()
    rec, status, why, t_stop = _loop(ctrl, plant, xi, T, ticks, out, float(max_state_norm))
    wall = time.perf_counter() - wall0
    message = f"reached t_final = {ticks * T:g} s"
    if status != "success":
        recorded = bool(rec.t) and rec.t[-1] == t_stop
        where = (np.array2string(rec.q[-1], precision=6, separator=", ") if recorded
                 else "not finite")
        message = f"{why} at t = {t_stop:.6g} s, q = {where} {names}"
    stages = 4 if plant.model.opt.integrator == plant._mj.mjtIntegrator.mjINT_RK4 else 1
    nfev = stages * plant.steps_for(T) * round(t_stop / T)
    return _trajectory(ctrl, rec, status, message, T, nfev, wall, diagnostics)


def _schedule(control_period: Any, t_final: Any, substeps: Any, n_out: Any
              ) -> tuple[float, int, np.ndarray]:
    T = _positive(control_period, "control_period [s]")
    t_final = _positive(t_final, "t_final [s]")
    ticks = round(t_final / T)
    if ticks < 1 or abs(ticks * T - t_final) > 1e-9 * t_final:
        raise ConfigurationError(
            f"t_final = {t_final!r} s must be a whole number of control periods "
            f"T = {T!r} s"
        )
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise ConfigurationError(f"substeps must be an integer >= 1, got {substeps!r}")
    if not (isinstance(n_out, (int, np.integer)) and 2 <= n_out):
        raise ConfigurationError(f"n_out must be an integer >= 2, got {n_out!r}")
    out = np.unique(np.round(np.linspace(0, ticks, int(n_out))).astype(int))
    return T, int(ticks), out


def _plant_for(plant: Any, robot: Any, h: float) -> MujocoPlant:
    if plant is None:
        plant = robot
    if not isinstance(plant, MujocoPlant):
        if tuple(getattr(plant, "coordinate_names", ())) != tuple(robot.coordinate_names):
            raise SimulationError(
                f"plant coordinates {tuple(getattr(plant, 'coordinate_names', ()))} differ "
                f"from the controller's {tuple(robot.coordinate_names)}"
            )
        return MujocoPlant(plant, timestep=h)
    if tuple(plant.robot.coordinate_names) != tuple(robot.coordinate_names):
        raise SimulationError(
            f"plant coordinates {plant.robot.coordinate_names} differ from the controller's "
            f"{robot.coordinate_names}"
        )
    return plant


def _signals(ctrl: Any, q: np.ndarray, v: np.ndarray, tau: np.ndarray, z1: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(u, y_d, K, H_d, U) at one sample, NaN where the controller lacks the method."""
    m = tau.shape[0]
    nan = np.full(m, np.nan)

    def call(name: str, *args: Any, default: Any) -> Any:
        f = getattr(ctrl, name, None)
        if f is None or (name == "storage" and not np.all(np.isfinite(z1))):
            return default
        try:
            return f(*args)
        except PidPbcError:
            return default

    u = np.asarray(call("input_u", q, tau, default=nan), dtype=float)
    yd = np.asarray(call("y_d", q, v, default=nan), dtype=float)
    K = np.asarray(call("nonlinear_gain", q, default=np.full((m, m), np.nan)),
                   dtype=float).reshape(m, m)
    H_d = float(call("lyapunov", q, v, default=np.nan))
    U = float(call("storage", q, v, z1, default=np.nan))
    return u, yd, K, H_d, U


def _det(K: np.ndarray) -> np.ndarray:
    out = np.full(K.shape[0], np.nan)
    finite = np.all(np.isfinite(K), axis=(1, 2))
    if np.any(finite):
        out[finite] = np.linalg.det(K[finite])
    return out


def _trajectory(ctrl: Any, rec: _Record, status: str, message: str, T: float, nfev: int,
                wall: float, diagnostics: bool) -> Any:
    from ..simulate import Trajectory

    robot = ctrl.robot
    n, m, N = robot.n, robot.m, len(rec.t)
    xi = np.array(rec.xi, dtype=float).reshape(N, -1)
    z1 = xi[:, :m] if xi.shape[1] >= m else np.full((N, m), np.nan)
    z2 = xi[:, m:2 * m] if xi.shape[1] == 2 * m else None
    tau = np.array(rec.tau, dtype=float).reshape(N, m)
    q, v = np.array(rec.q).reshape(N, n), np.array(rec.v).reshape(N, n)
    u, yd = np.full((N, m), np.nan), np.full((N, m), np.nan)
    K = np.full((N, m, m), np.nan)
    H_d, U = np.full(N, np.nan), np.full(N, np.nan)
    if diagnostics:
        for k in range(N):
            u[k], yd[k], K[k], H_d[k], U[k] = _signals(ctrl, q[k], v[k], tau[k], z1[k])
    return Trajectory(
        t=np.array(rec.t, dtype=float), q=q, v=v, qdd=np.array(rec.qdd).reshape(N, n),
        tau=tau, u=u, z1=z1, z2=z2, y_d=yd, K=K,
        det_K=_det(K), H_d=H_d, U=U,
        q_star=np.tile(np.asarray(ctrl.q_star, dtype=float), (N, 1)),
        status=status, message=message, coordinate_names=tuple(robot.coordinate_names),
        robot_name=str(getattr(robot, "name", "")), control_period=T, form="integrator",
        nfev=nfev, wall_time=wall, controller=ctrl,
    )
