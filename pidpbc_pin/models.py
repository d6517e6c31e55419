"""Bundled benchmark robots, generated from physical parameters.

Each benchmark of Romero, Donaire, Ortega (2018) and its companions is described by a
dataclass of physical parameters (SI units) and a function that builds its URDF with
``yourdfpy`` and returns the XML text. The files shipped in ``urdf/`` (the
package data ``pidpbc_pin.urdf``) are exactly the output of these functions for the default
parameters; ``python -m pidpbc_pin.models`` regenerates them.

Every URDF declares its actuated joints with ``<transmission>`` elements, so
``Robot.from_urdf(path)`` finds them without an ``actuated`` argument, and carries visual
geometry made of boxes, cylinders and spheres only. What URDF cannot say (joint springs, the
value of gravity) is kept in the registry and passed to :class:`~pidpbc_pin.robot.Robot` by
:func:`load_model`.

Bodies that only translate (carts, bridges, trolleys, pucks) are written with zero rotational
inertia: it never enters M(q). Point masses on revolute joints get a rotational inertia only
where M(q) would otherwise be singular somewhere in the joint range.

>>> import pidpbc_pin as pp
>>> pp.bundled_models()
('cart_pole', 'cart_pendulum_incline', 'inertia_wheel_pendulum', 'overhead_crane', \
'spherical_pendulum_puck', 'two_mass_spring')
>>> robot = pp.load_model("overhead_crane", rope_length=0.8)
>>> robot.coordinate_names
('sway1', 'sway2', 'bridge', 'trolley')
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias, TypedDict

import numpy as np
from lxml import etree

from ._lazy import LazyModule
from ._urdf import rpy_matrix
from .errors import ModelParameterError, UnknownModelError, URDFError
from .protocols import FloatArray
from .robot import Robot

if sys.version_info >= (3, 11):
    from importlib.resources.abc import Traversable
else:  # pragma: no cover - Python 3.10 (importlib.abc.Traversable is deprecated from 3.12)
    from importlib.abc import Traversable

# yourdfpy (and trimesh with it) takes most of a second to import: only generating a URDF from
# parameters needs it, not loading a bundled one.
if TYPE_CHECKING:
    import yourdfpy
else:
    yourdfpy = LazyModule("yourdfpy")

__all__ = [
    "CartPendulumInclineParams",
    "CartPoleParams",
    "InertiaWheelPendulumParams",
    "MODELS",
    "ModelParameterError",
    "ModelSpec",
    "OverheadCraneParams",
    "SphericalPendulumPuckParams",
    "TwoMassSpringParams",
    "UnknownModelError",
    "bundled_models",
    "cart_pendulum_incline",
    "cart_pole",
    "inertia_wheel_pendulum",
    "load_model",
    "main",
    "overhead_crane",
    "spherical_pendulum_puck",
    "two_mass_spring",
    "urdf_path",
    "write_all",
]

#: Package holding the shipped URDF files.
URDF_PACKAGE = "pidpbc_pin.urdf"


# ---------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class CartPoleParams:
    """Cart-pole: a cart on a horizontal rail carrying a pole with a point-mass bob.

    q = (pole, cart): pole angle from the upright vertical [rad], positive tilting the bob
    towards +x; cart position along x [m], actuated.

    .. math::

        M = \\begin{bmatrix} m l^2 & m l \\cos q_u \\\\ m l \\cos q_u & M_c + m
        \\end{bmatrix}, \\qquad V = m g l \\cos q_u.

    Attributes:
        cart_mass: M_c [kg].
        bob_mass: m [kg].
        length: pivot-to-bob distance l [m].
        gravity: g [m/s^2], acting along -z.
        rail_half_length: travel of the cart, the joint limits +-this [m].
    """

    cart_mass: float = 1.0
    bob_mass: float = 0.1
    length: float = 0.5
    gravity: float = 9.81
    rail_half_length: float = 1.0


@dataclass(frozen=True)
class CartPendulumInclineParams:
    """Cart-pendulum on an inclined plane, Sec. 6.2 of Romero et al. 2018 (defaults there).

    q = (pendulum, cart): pendulum angle from the upright vertical [rad]; cart position along
    the slope [m], increasing down the slope, actuated. With a point-mass pendulum,

    .. math::

        M(q_u) = \\begin{bmatrix} m l^2 & m l \\cos(q_u - \\psi) \\\\
        m l \\cos(q_u - \\psi) & M_c + m \\end{bmatrix}, \\qquad
        V(q) = m g l \\cos q_u - (M_c + m) g \\sin(\\psi)\\, q_a + \\text{const}.

    Attributes:
        pendulum_mass: m [kg].
        cart_mass: M_c [kg].
        length: pendulum length l [m].
        incline: inclination psi of the plane [rad] (paper: 20 deg).
        gravity: g [m/s^2], acting along -z.
        rail_half_length: travel of the cart along the slope, joint limits +-this [m].
        pivot_height: height of the pendulum pivot above the slope, normal to it [m]
            (adds a constant to V only).
    """

    pendulum_mass: float = 0.14
    cart_mass: float = 0.44
    length: float = 0.215
    incline: float = math.radians(20.0)
    gravity: float = 9.81
    rail_half_length: float = 1.0
    pivot_height: float = 0.05


@dataclass(frozen=True)
class InertiaWheelPendulumParams:
    """Inertia-wheel pendulum: a pendulum with a motor-driven wheel at its tip.

    q = (pendulum, wheel): pendulum angle from the upright vertical [rad] and wheel angle
    relative to the pendulum [rad], both continuous joints about y; the wheel is actuated.
    With the wheel's centre of mass on its axis (``wheel_com_offset = 0``),

    .. math::

        M = \\begin{bmatrix} I_1 + m_1 l_1^2 + m_2 l^2 + I_2 & I_2 \\\\ I_2 & I_2
        \\end{bmatrix}, \\qquad V = (m_1 l_1 + m_2 l)\\, g \\cos q_u.

    An offset e of the wheel's centre of mass from its axis makes M depend on q_a
    (A2 fails): :math:`M_{11} \\mathrel{+}= m_2 e^2 - 2 m_2 l e \\sin q_a`,
    :math:`M_{12} \\mathrel{+}= m_2 e^2 - m_2 l e \\sin q_a`, :math:`M_{22} \\mathrel{+}= m_2 e^2`.

    Attributes:
        pendulum_mass: m_1 [kg].
        pendulum_com: distance l_1 from the pivot to the pendulum's centre of mass [m].
        pendulum_inertia: I_1, pendulum inertia about its centre of mass, about y [kg m^2].
        pendulum_length: distance l from the pivot to the wheel axis [m].
        wheel_mass: m_2 [kg].
        wheel_inertia: I_2, wheel inertia about its centre of mass, about y [kg m^2].
        wheel_radius: radius of the drawn wheel [m] (visual only).
        wheel_com_offset: e, distance of the wheel's centre of mass from its axis [m].
        gravity: g [m/s^2], acting along -z.
    """

    pendulum_mass: float = 0.2
    pendulum_com: float = 0.15
    pendulum_inertia: float = 1.5e-3
    pendulum_length: float = 0.3
    wheel_mass: float = 0.3
    wheel_inertia: float = 9.6e-4
    wheel_radius: float = 0.08
    wheel_com_offset: float = 0.0
    gravity: float = 9.81


@dataclass(frozen=True)
class OverheadCraneParams:
    """4-DOF overhead crane: bridge along x, trolley along y, payload on a rope.

    q = (sway1, sway2, bridge, trolley). The rope hangs from the trolley; sway1 rotates it
    about x, sway2 about the rotated y axis, so the payload sits at

    .. math::

        r(\\theta) = R_x(\\theta_1) R_y(\\theta_2) (0, 0, -l)
        = (-l s_2,\\; l s_1 c_2,\\; -l c_1 c_2)

    from the hoist point. M depends only on the sway angles and m_aa = diag(M_x + M_y + m,
    M_y + m) is constant.

    Attributes:
        bridge_mass: M_x [kg], moves along x.
        trolley_mass: M_y [kg], rides the bridge along y.
        payload_mass: m [kg].
        rope_length: l [m].
        payload_inertia: I_b, isotropic rotational inertia of the payload about its centre
            [kg m^2]; small but positive, since a point mass makes M singular at
            sway2 = +-pi/2 (rope along x: sway1 then moves nothing).
        gravity: g [m/s^2], acting along -z.
        rail_half_length: travel of the bridge and of the trolley, joint limits +-this [m].
        hoist_height: height of the hoist point above the floor [m] (visual and a
            constant in V).
    """

    bridge_mass: float = 5.0
    trolley_mass: float = 2.0
    payload_mass: float = 1.0
    rope_length: float = 1.0
    payload_inertia: float = 1e-4
    gravity: float = 9.81
    rail_half_length: float = 1.0
    hoist_height: float = 1.5


@dataclass(frozen=True)
class SphericalPendulumPuckParams:
    """Spherical pendulum on a puck: a puck driven in x and y carrying an upright pendulum.

    q = (tilt1, tilt2, puck_x, puck_y). tilt1 rotates the pendulum about x, tilt2 about the
    rotated y axis, so the bob sits at

    .. math::

        r(\\theta) = R_x(\\theta_1) R_y(\\theta_2) (0, 0, l) = (l s_2,\\; -l s_1 c_2,\\; l c_1 c_2)

    from the pivot (upright at theta = 0). m_aa = (M_p + m) I_2.

    Attributes:
        puck_mass: M_p [kg].
        bob_mass: m [kg].
        length: pivot-to-bob distance l [m].
        bob_inertia: isotropic rotational inertia of the bob [kg m^2]; small but positive
            for the same reason as the crane's payload (M singular at tilt2 = +-pi/2).
        gravity: g [m/s^2], acting along -z.
        travel_half_length: travel of the puck in x and y, joint limits +-this [m].
        pivot_height: height of the pivot above the floor [m] (visual and a constant in V).
    """

    puck_mass: float = 1.0
    bob_mass: float = 0.2
    length: float = 0.5
    bob_inertia: float = 1e-5
    gravity: float = 9.81
    travel_half_length: float = 1.0
    pivot_height: float = 0.1


@dataclass(frozen=True)
class TwoMassSpringParams:
    """Two masses on one horizontal axis joined by a spring (linear system, Sec. 6.1).

    q = (spring, mass1): elongation of the spring, i.e. position of mass 2 relative to its
    rest position on mass 1 [m], unactuated; position of mass 1 [m], actuated. M is constant,

    .. math::

        M = \\begin{bmatrix} m_2 & m_2 \\\\ m_2 & m_1 + m_2 \\end{bmatrix}, \\qquad
        V = \\tfrac12 k q_u^2 + \\tfrac12 k_a q_a^2,

    and gravity has no effect (the axis is horizontal).

    Attributes:
        mass1: m_1 [kg].
        mass2: m_2 [kg].
        stiffness: k of the spring between the masses [N/m].
        base_stiffness: k_a of an optional spring from mass 1 to the wall [N/m] (0: none).
        spacing: rest distance between the masses [m] (visual and kinematic offset).
        travel_half_length: joint limits +-this for both coordinates [m].
    """

    mass1: float = 1.0
    mass2: float = 0.5
    stiffness: float = 2.0
    base_stiffness: float = 0.0
    spacing: float = 0.5
    travel_half_length: float = 0.4


# Which parameters must be > 0, >= 0, or only finite. Anything unlisted must be > 0.
_NONNEGATIVE = {
    "pendulum_inertia",
    "wheel_inertia",
    "payload_inertia",
    "bob_inertia",
    "base_stiffness",
    "pivot_height",
    "pendulum_com",
    "gravity",
}
_ANY_FINITE = {"incline", "wheel_com_offset"}

#: Units of the parameters, by a part of their name; any other parameter is a length [m].
_UNITS = (
    ("mass", "kg"),
    ("inertia", "kg m^2"),
    ("stiffness", "N/m"),
    ("gravity", "m/s^2"),
    ("incline", "rad"),
)


def _unit(name: str) -> str:
    return next((unit for part, unit in _UNITS if part in name), "m")


# ---------------------------------------------------------------------------- registry
#: The parameter dataclass of one of the bundled models.
ModelParams: TypeAlias = (
    "CartPoleParams | CartPendulumInclineParams | InertiaWheelPendulumParams "
    "| OverheadCraneParams | SphericalPendulumPuckParams | TwoMassSpringParams"
)


class _RobotOptions(TypedDict, total=False):
    """What URDF cannot carry: keyword arguments of :meth:`Robot.from_urdf`."""

    gravity: tuple[float, float, float]
    springs: dict[str, float]


def _gravity_option(p: Any) -> _RobotOptions:
    return {"gravity": (0.0, 0.0, -float(p.gravity))}


def _two_mass_options(p: TwoMassSpringParams) -> _RobotOptions:
    springs = {"spring": float(p.stiffness)}
    if p.base_stiffness:
        springs["mass1"] = float(p.base_stiffness)
    return {"springs": springs}


@dataclass(frozen=True)
class ModelSpec:
    """A bundled model: its parameters, URDF builder and what URDF cannot carry.

    Attributes:
        name: model name (file ``urdf/<name>.urdf``, installed as ``pidpbc_pin.urdf``).
        params_type: dataclass of its parameters, defaults included.
        build: params -> (yourdfpy.Robot, names of the actuated joints).
        options: params -> keyword arguments for :meth:`Robot.from_urdf` (gravity, springs).
        summary: one line on the model and its source.
    """

    name: str
    params_type: type[ModelParams]
    build: Callable[[Any], tuple[yourdfpy.Robot, list[str]]]
    options: Callable[[Any], _RobotOptions]
    summary: str

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self.params_type))

    def parameters(self, overrides: Mapping[str, float] | None = None) -> ModelParams:
        """The parameter dataclass with ``overrides`` applied, each checked."""
        valid = self.parameter_names
        values = {}
        for key, value in (overrides or {}).items():
            bad = functools.partial(ModelParameterError, self.name, key, valid_parameters=valid)
            if key not in valid:
                raise bad("unknown parameter")
            try:
                x = float(value)
            except (TypeError, ValueError) as exc:
                raise bad(f"expected a number, got {value!r}") from exc
            if not math.isfinite(x):
                raise bad(f"must be finite, got {x!r}")
            sign = "" if key in _ANY_FINITE else ">=" if key in _NONNEGATIVE else ">"
            if (sign and x < 0.0) or (sign == ">" and x == 0.0):
                raise bad(f"must be {sign} 0, got {x!r}")
            values[key] = x
        return self.params_type(**values)

    def urdf(self, params: ModelParams) -> str:
        """URDF XML of the model for a parameter dataclass."""
        robot, actuated = self.build(params)
        opts = self.options(params)
        extras = [f"actuated joints (transmissions): {', '.join(actuated)}"]
        if "springs" in opts:
            springs = ", ".join(f"{j}: {k!r}" for j, k in opts["springs"].items())
            extras.append(f"joint springs, not expressible in URDF (joint: stiffness): {springs}")
        if "gravity" in opts:
            extras.append(f"gravity [m/s^2]: {tuple(opts['gravity'])!r}")
        # yourdfpy's writer, then the transmissions and a header comment
        urdf = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
        if not urdf.validate():
            raise URDFError(f"generated URDF of {self.name!r} is invalid: {urdf.errors}")
        tree = urdf.write_xml()
        root = tree.getroot()
        for joint in actuated:
            _write_transmission(root, joint)
        lines = [
            f"Generated by pidpbc_pin.models.{self.name}() from the parameters below;",
            "do not edit: regenerate with `python -m pidpbc_pin.models`.",
            *(
                f"  {f.name} = {getattr(params, f.name)!r} [{_unit(f.name)}]"
                for f in fields(params)
            ),
            *extras,
            f"pidpbc_pin.load_model({self.name!r}) passes gravity and springs to the Robot.",
        ]
        root.addprevious(etree.Comment("\n  " + "\n  ".join(lines) + "\n"))
        text = etree.tostring(tree, pretty_print=True, xml_declaration=True, encoding="utf-8")
        return text.decode("utf-8")


#: The bundled models by name, in registry order (each builder below registers itself).
MODELS: dict[str, ModelSpec] = {}

_Builder: TypeAlias = Callable[[Any], tuple["yourdfpy.Robot", list[str]]]


def _model(
    params_type: type[ModelParams],
    summary: str,
    options: Callable[[Any], _RobotOptions] = _gravity_option,
) -> Callable[[_Builder], _Builder]:
    """Register a builder ``_build_<name>`` in :data:`MODELS` as the model ``<name>``."""

    def register(build: _Builder) -> _Builder:
        name = build.__name__.removeprefix("_build_")
        MODELS[name] = ModelSpec(name, params_type, build, options, summary)
        return build

    return register


# ---------------------------------------------------------------------------- URDF helpers
_COLORS = {
    "steel": (0.55, 0.57, 0.6, 1.0),
    "blue": (0.15, 0.35, 0.75, 1.0),
    "orange": (0.95, 0.5, 0.1, 1.0),
    "red": (0.8, 0.15, 0.15, 1.0),
    "dark": (0.2, 0.2, 0.22, 1.0),
    "green": (0.2, 0.6, 0.3, 1.0),
    "ground": (0.75, 0.75, 0.7, 1.0),
}

_ACTUATED_EFFORT = 1000.0  # [N] or [N m]; informative only, Pinocchio does not clamp
_VELOCITY_LIMIT = 100.0  # [m/s] or [rad/s]; informative only
_EFFORT_INTERFACE = "hardware_interface/EffortJointInterface"


def _pose(xyz: Sequence[float] = (0.0, 0.0, 0.0), rpy: Sequence[float] | None = None) -> FloatArray:
    """Homogeneous 4x4 transform from a translation and roll-pitch-yaw angles [m, rad]."""
    T = np.eye(4)
    if rpy is not None:
        T[:3, :3] = rpy_matrix(np.array(rpy, dtype=float))
    T[:3, 3] = [float(x) for x in xyz]
    return T


def _visual(
    name: str,
    color: str,
    shape: str,
    *size: float,
    xyz: Sequence[float] = (0.0, 0.0, 0.0),
    rpy: Sequence[float] | None = None,
) -> yourdfpy.Visual:
    """A visual of one primitive: ``"box"`` (size x, y, z), ``"cylinder"`` (radius, length;
    URDF cylinders lie along the z axis of their frame) or ``"sphere"`` (radius) [m]."""
    if shape == "box":
        primitive = yourdfpy.Box(size=np.array(size, dtype=float))
    elif shape == "cylinder":
        primitive = yourdfpy.Cylinder(radius=float(size[0]), length=float(size[1]))
    else:
        primitive = yourdfpy.Sphere(radius=float(size[0]))
    return yourdfpy.Visual(
        name=name,
        origin=_pose(xyz, rpy),
        geometry=yourdfpy.Geometry(**{shape: primitive}),
        material=yourdfpy.Material(name=color, color=yourdfpy.Color(rgba=np.array(_COLORS[color]))),
    )


def _link(name: str, inertial: yourdfpy.Inertial | None = None) -> yourdfpy.Link:
    """A link without visuals (:func:`_chain` gives it those that follow it)."""
    return yourdfpy.Link(name=name, inertial=inertial)


def _inertial(
    mass: float, com: Sequence[float] = (0.0, 0.0, 0.0), diag: Sequence[float] = (0.0, 0.0, 0.0)
) -> yourdfpy.Inertial:
    """Inertial of a body of ``mass`` [kg] at ``com`` [m], principal moments ``diag`` [kg m^2]."""
    return yourdfpy.Inertial(
        origin=_pose(com), mass=float(mass), inertia=np.diag([float(d) for d in diag])
    )


def _joint(
    name: str,
    kind: str,
    axis: Sequence[float],
    span: float | None = None,
    xyz: Sequence[float] | None = None,
) -> yourdfpy.Joint:
    """A one-DOF joint with the limits -span..span (none for ``span=None``), at ``xyz`` [m]
    in its parent link; its links and effort limit are set by :func:`_chain`."""
    return yourdfpy.Joint(
        name=name,
        type=kind,
        origin=None if xyz is None else _pose(xyz),
        axis=np.array([float(a) for a in axis]),
        limit=yourdfpy.Limit(
            effort=0.0, velocity=_VELOCITY_LIMIT, lower=None if span is None else -span, upper=span
        ),
    )


def _chain(
    name: str, actuated: Sequence[str], *parts: yourdfpy.Link | yourdfpy.Visual | yourdfpy.Joint
) -> tuple[yourdfpy.Robot, list[str]]:
    """The robot of a serial chain listed from the world outwards, and its actuated joints in
    joint order. Each visual belongs to the link before it; the k-th joint moves the
    (k+1)-th link relative to the k-th one. Links and joints are written in this order;
    actuated joints get the effort limit :data:`_ACTUATED_EFFORT`, unactuated ones 0: no
    actuator acts on them."""
    links: list[yourdfpy.Link] = []
    joints: list[yourdfpy.Joint] = []
    for part in parts:
        if isinstance(part, yourdfpy.Visual):
            links[-1].visuals.append(part)
        elif isinstance(part, yourdfpy.Joint):
            joints.append(part)
        else:
            links.append(part)
    for joint, parent, child in zip(joints, links[:-1], links[1:], strict=True):
        joint.parent, joint.child = parent.name, child.name
        joint.limit.effort = _ACTUATED_EFFORT if joint.name in actuated else 0.0
    order = [j.name for j in joints if j.name in actuated]
    return yourdfpy.Robot(name=name, links=links, joints=joints), order


def _write_transmission(parent: etree._Element, joint: str) -> None:
    """ROS-style ``<transmission>`` of an effort-driven joint; yourdfpy's writer leaves
    transmissions out."""
    el = etree.SubElement(parent, "transmission", attrib={"name": f"{joint}_transmission"})
    etree.SubElement(el, "type").text = "transmission_interface/SimpleTransmission"
    jel = etree.SubElement(el, "joint", attrib={"name": joint})
    etree.SubElement(jel, "hardwareInterface").text = _EFFORT_INTERFACE
    ael = etree.SubElement(el, "actuator", attrib={"name": f"{joint}_motor"})
    etree.SubElement(ael, "hardwareInterface").text = _EFFORT_INTERFACE
    etree.SubElement(ael, "mechanicalReduction").text = repr(1.0)


# ---------------------------------------------------------------------------- builders
_PI = math.pi


@_model(CartPoleParams, "cart-pole, point-mass bob, pole angle from upright")
def _build_cart_pole(p: CartPoleParams) -> tuple[yourdfpy.Robot, list[str]]:
    L, r = p.length, p.rail_half_length
    return _chain(
        "cart_pole",
        ["cart"],
        _link("world"),
        _visual("rail", "steel", "box", 2 * r + 0.4, 0.04, 0.02, xyz=(0, 0, -0.06)),
        _joint("cart", "prismatic", (1, 0, 0), r),
        _link("cart_link", _inertial(p.cart_mass)),
        _visual("cart_body", "blue", "box", 0.3, 0.2, 0.1),
        _joint("pole", "revolute", (0, 1, 0), _PI),
        _link("pole_link", _inertial(p.bob_mass, com=(0.0, 0.0, L))),
        _visual("pole_rod", "dark", "cylinder", 0.01, L, xyz=(0.0, 0.0, L / 2)),
        _visual("pole_bob", "orange", "sphere", 0.04, xyz=(0.0, 0.0, L)),
    )


@_model(
    CartPendulumInclineParams, "cart-pendulum on an inclined plane, Sec. 6.2 of Romero et al. 2018"
)
def _build_cart_pendulum_incline(p: CartPendulumInclineParams) -> tuple[yourdfpy.Robot, list[str]]:
    # Cart position x_c = q_a d with d = (cos psi, 0, -sin psi): down the slope as q_a grows,
    # so the cart's potential is -M_c g sin(psi) q_a. Pendulum frame not rotated, axis +y:
    # bob at x_c + h n + l (sin q_u, 0, cos q_u), n = (sin psi, 0, cos psi) the slope normal;
    # the cross term of the kinetic energy is m l qd_u qd_a d.(cos q_u, 0, -sin q_u)
    # = m l cos(q_u - psi), and V = m g l cos q_u - (M_c + m) g sin(psi) q_a + m g h cos psi.
    psi, L, h, r = p.incline, p.length, p.pivot_height, p.rail_half_length
    c, s = math.cos(psi), math.sin(psi)
    n = (s, 0.0, c)
    cart_h = 0.06
    tilt = (0.0, psi, 0.0)
    below = (-0.005 * s, 0, -0.005 * c)  # the slope's top face through the origin
    cart_pose = tuple(0.5 * cart_h * x for x in n)
    # The pendulum joint is created after the cart joint but must come first in q: the Robot
    # orders coordinates (q_u, q_a) itself.
    return _chain(
        "cart_pendulum_incline",
        ["cart"],
        _link("world"),
        _visual("incline", "ground", "box", 2 * r + 0.5, 0.3, 0.01, xyz=below, rpy=tilt),
        _joint("cart", "prismatic", (c, 0.0, -s), r),
        _link("cart_link", _inertial(p.cart_mass)),
        _visual("cart_body", "blue", "box", 0.2, 0.12, cart_h, xyz=cart_pose, rpy=tilt),
        _joint("pendulum", "revolute", (0, 1, 0), _PI, tuple(h * x for x in n)),
        _link("pendulum_link", _inertial(p.pendulum_mass, com=(0.0, 0.0, L))),
        _visual("pendulum_rod", "dark", "cylinder", 0.006, L, xyz=(0.0, 0.0, L / 2)),
        _visual("pendulum_bob", "orange", "sphere", 0.025, xyz=(0.0, 0.0, L)),
    )


@_model(InertiaWheelPendulumParams, "inertia-wheel pendulum, continuous joints, wheel actuated")
def _build_inertia_wheel_pendulum(
    p: InertiaWheelPendulumParams,
) -> tuple[yourdfpy.Robot, list[str]]:
    L, e, rw = p.pendulum_length, p.wheel_com_offset, p.wheel_radius
    I1, I2 = p.pendulum_inertia, p.wheel_inertia
    # A rod along z: I1 about x and y, none about its own axis.
    rod = _inertial(p.pendulum_mass, com=(0.0, 0.0, p.pendulum_com), diag=(I1, I1, 0.0))
    # A thin disc with its axis along y: I2 about y, I2/2 about x and z.
    disc = _inertial(p.wheel_mass, com=(e, 0.0, 0.0), diag=(I2 / 2, I2, I2 / 2))
    return _chain(
        "inertia_wheel_pendulum",
        ["wheel"],
        _link("world"),
        _visual("base", "steel", "box", 0.1, 0.1, 0.3, xyz=(0, -0.08, -0.15)),
        _joint("pendulum", "continuous", (0, 1, 0)),
        _link("pendulum_link", rod),
        _visual("pendulum_rod", "dark", "box", 0.03, 0.02, L, xyz=(0.0, 0.0, L / 2)),
        _joint("wheel", "continuous", (0, 1, 0), None, (0, 0, L)),
        _link("wheel_link", disc),
        _visual("wheel_disc", "blue", "cylinder", rw, 0.01, xyz=(0, 0.02, 0), rpy=(_PI / 2, 0, 0)),
        _visual("wheel_marker", "orange", "box", 0.02, 0.012, rw, xyz=(0.0, 0.02, rw / 2)),
    )


@_model(OverheadCraneParams, "4-DOF overhead crane, bridge and trolley actuated")
def _build_overhead_crane(p: OverheadCraneParams) -> tuple[yourdfpy.Robot, list[str]]:
    L, r, H, Ib = p.rope_length, p.rail_half_length, p.hoist_height, p.payload_inertia
    runway = (2 * r + 0.4, 0.05, 0.05)
    return _chain(
        "overhead_crane",
        ["bridge", "trolley"],
        _link("world"),
        _visual("runway_left", "steel", "box", *runway, xyz=(0.0, -(r + 0.15), H)),
        _visual("runway_right", "steel", "box", *runway, xyz=(0.0, r + 0.15, H)),
        _visual("floor", "ground", "box", 2 * r + 0.4, 2 * r + 0.4, 0.01, xyz=(0, 0, -0.005)),
        _joint("bridge", "prismatic", (1, 0, 0), r, (0.0, 0.0, H)),
        _link("bridge_link", _inertial(p.bridge_mass)),
        _visual("bridge_beam", "blue", "box", 0.1, 2 * r + 0.35, 0.06, xyz=(0.0, 0.0, 0.06)),
        _joint("trolley", "prismatic", (0, 1, 0), r),
        _link("trolley_link", _inertial(p.trolley_mass)),
        _visual("trolley_body", "orange", "box", 0.16, 0.16, 0.06),
        _joint("sway1", "revolute", (1, 0, 0), _PI / 2),
        _link("sway1_link"),
        _joint("sway2", "revolute", (0, 1, 0), _PI / 2),
        _link("payload_link", _inertial(p.payload_mass, com=(0.0, 0.0, -L), diag=(Ib, Ib, Ib))),
        _visual("rope", "dark", "cylinder", 0.004, L, xyz=(0.0, 0.0, -L / 2)),
        _visual("payload", "red", "sphere", 0.06, xyz=(0.0, 0.0, -L)),
    )


@_model(SphericalPendulumPuckParams, "upright spherical pendulum on a puck actuated in x and y")
def _build_spherical_pendulum_puck(
    p: SphericalPendulumPuckParams,
) -> tuple[yourdfpy.Robot, list[str]]:
    L, r, h, Ib = p.length, p.travel_half_length, p.pivot_height, p.bob_inertia
    return _chain(
        "spherical_pendulum_puck",
        ["puck_x", "puck_y"],
        _link("world"),
        _visual("floor", "ground", "box", 2 * r + 0.6, 2 * r + 0.6, 0.01, xyz=(0, 0, -0.005)),
        _joint("puck_x", "prismatic", (1, 0, 0), r),
        _link("puck_x_link"),
        _joint("puck_y", "prismatic", (0, 1, 0), r),
        _link("puck_link", _inertial(p.puck_mass)),
        _visual("puck_body", "blue", "cylinder", 0.15, 0.05, xyz=(0.0, 0.0, 0.025)),
        _joint("tilt1", "revolute", (1, 0, 0), _PI / 2, (0, 0, h)),
        _link("tilt1_link"),
        _joint("tilt2", "revolute", (0, 1, 0), _PI / 2),
        _link("bob_link", _inertial(p.bob_mass, com=(0.0, 0.0, L), diag=(Ib, Ib, Ib))),
        _visual("pendulum_rod", "dark", "cylinder", 0.008, L, xyz=(0.0, 0.0, L / 2)),
        _visual("pendulum_bob", "orange", "sphere", 0.04, xyz=(0.0, 0.0, L)),
    )


@_model(
    TwoMassSpringParams, "two masses and a spring, linear system of Sec. 6.1", _two_mass_options
)
def _build_two_mass_spring(p: TwoMassSpringParams) -> tuple[yourdfpy.Robot, list[str]]:
    r, d = p.travel_half_length, p.spacing
    return _chain(
        "two_mass_spring",
        ["mass1"],
        _link("world"),
        _visual("wall", "steel", "box", 0.02, 0.3, 0.3, xyz=(-r - 0.15, 0.0, 0.0)),
        _visual("rail", "ground", "box", 2 * r + d + 0.5, 0.04, 0.01, xyz=(d / 2, 0, -0.055)),
        _joint("mass1", "prismatic", (1, 0, 0), r),
        _link("mass1_link", _inertial(p.mass1)),
        _visual("mass1_body", "blue", "box", 0.1, 0.1, 0.1),
        _visual(
            "spring_coil",
            "green",
            "cylinder",
            0.01,
            d - 0.1,
            xyz=(d / 2, 0, 0),
            rpy=(0, _PI / 2, 0),
        ),
        _joint("spring", "prismatic", (1, 0, 0), r, (d, 0.0, 0.0)),
        _link("mass2_link", _inertial(p.mass2)),
        _visual("mass2_body", "orange", "box", 0.1, 0.1, 0.1),
    )


def _spec(name: str) -> ModelSpec:
    try:
        return MODELS[name]
    except (KeyError, TypeError):
        raise UnknownModelError(str(name), tuple(MODELS)) from None


def bundled_models() -> tuple[str, ...]:
    """Names of the bundled benchmark models, in registry order."""
    return tuple(MODELS)


def _generate(name: str, params: Mapping[str, float]) -> str:
    spec = _spec(name)
    return spec.urdf(spec.parameters(params))


def cart_pole(**params: float) -> str:
    """URDF XML of the cart-pole; keyword arguments override :class:`CartPoleParams`."""
    return _generate("cart_pole", params)


def cart_pendulum_incline(**params: float) -> str:
    """URDF XML of the cart-pendulum on an inclined plane (Sec. 6.2 of Romero et al. 2018).

    Keyword arguments override :class:`CartPendulumInclineParams`; the defaults are the
    paper's (m = 0.14 kg, M_c = 0.44 kg, l = 0.215 m, psi = 20 deg).
    """
    return _generate("cart_pendulum_incline", params)


def inertia_wheel_pendulum(**params: float) -> str:
    """URDF XML of the inertia-wheel pendulum; overrides :class:`InertiaWheelPendulumParams`."""
    return _generate("inertia_wheel_pendulum", params)


def overhead_crane(**params: float) -> str:
    """URDF XML of the 4-DOF overhead crane; overrides :class:`OverheadCraneParams`."""
    return _generate("overhead_crane", params)


def spherical_pendulum_puck(**params: float) -> str:
    """URDF XML of the spherical pendulum on a puck; overrides
    :class:`SphericalPendulumPuckParams`."""
    return _generate("spherical_pendulum_puck", params)


def two_mass_spring(**params: float) -> str:
    """URDF XML of the two-mass-spring system; overrides :class:`TwoMassSpringParams`.

    The spring is not in the URDF: :func:`load_model` passes it to the Robot.
    """
    return _generate("two_mass_spring", params)


def _urdf_files() -> Traversable:
    """Where the bundled URDFs are: the package data ``pidpbc_pin.urdf`` of an install, or
    the top-level ``urdf/`` of a source tree whose package was imported without installing it
    (``python -m pytest`` in a checkout beside a non-editable install)."""
    try:
        return resources.files(URDF_PACKAGE)
    except ModuleNotFoundError:
        source_tree = Path(__file__).resolve().parents[1] / "urdf"
        if source_tree.is_dir():
            return source_tree
        raise


def urdf_path(name: str) -> Traversable:
    """The shipped URDF of a bundled model, as an ``importlib.resources`` Traversable."""
    _spec(name)
    return _urdf_files().joinpath(f"{name}.urdf")


def load_model(name: str, **params: float) -> Robot:
    """Load a bundled benchmark as a :class:`~pidpbc_pin.robot.Robot`.

    Without parameters the shipped file ``urdf/<name>.urdf`` is read from the
    package data; with parameters the URDF is generated on the fly. Actuated joints come
    from the URDF's transmissions; joint springs and gravity from the registry.

    Args:
        name: one of :func:`bundled_models`.
        params: overrides of the model's parameter dataclass (SI units).

    Raises:
        UnknownModelError: ``name`` is not a bundled model (the message lists them).
        ModelParameterError: unknown parameter or invalid value (the message lists them).
    """
    spec = _spec(name)
    p = spec.parameters(params)
    if params:
        xml = spec.urdf(p)
    else:
        resource = urdf_path(name)
        if not resource.is_file():
            raise URDFError(
                f"bundled URDF {name}.urdf is missing from the installed package "
                f"{URDF_PACKAGE}; regenerate it with `python -m pidpbc_pin.models`"
            )
        xml = resource.read_text(encoding="utf-8")
    return Robot.from_urdf(xml, actuated=None, name=name, **spec.options(p))


def write_all(directory: str | Path) -> list[Path]:
    """Write ``<name>.urdf`` of every bundled model (default parameters) into ``directory``.

    Returns:
        The paths written, in registry order.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / f"{name}.urdf" for name in MODELS]
    for path, spec in zip(written, MODELS.values(), strict=True):
        path.write_bytes(spec.urdf(spec.params_type()).encode("utf-8"))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pidpbc_pin.models [--out DIR]``: regenerate the bundled URDF files."""
    parser = argparse.ArgumentParser(
        prog="python -m pidpbc_pin.models",
        description="Regenerate the bundled benchmark URDFs from their default parameters.",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="output directory (default: the package's urdf/)"
    )
    args = parser.parse_args(argv)
    directory = args.out if args.out is not None else _urdf_files()
    if not isinstance(directory, Path):
        raise URDFError(
            f"the package data {URDF_PACKAGE} is not a directory on disk; pass --out DIR"
        )
    for path in write_all(directory):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
