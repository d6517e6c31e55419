"""Loading a robot: the arguments of :class:`~pidpbc_pin.robot.Robot` from a URDF, an
``example-robot-data`` name or Pinocchio objects, the argument, joint and actuation checks,
the load-time check that M(q) is not singular, the visual geometry and the URDF's declared
limits.

:class:`~pidpbc_pin.robot.Robot`'s constructors call these functions; nothing here imports
the class (the import runs one way: ``robot`` -> ``_loading`` -> ``_urdf``, ``_meshes``).
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import _meshes, _urdf
from .errors import ActuationError, ConfigurationError, MeshNotFoundWarning, URDFError
from .protocols import FloatArray

#: Effort and velocity limits of the ``pinocchio.Model`` at or beyond this are Pinocchio's
#: "no limit" (its default is the largest float64).
PINOCCHIO_NO_LIMIT = 1e300

#: Relative threshold on the smallest eigenvalue of M(q) (relative to its largest diagonal
#: entry) under which the inertia matrix counts as singular when a robot is built.
MASS_MATRIX_RTOL = 1e-10

#: Pinocchio joint types of the class (``JointModel.shortname()``) -> kind: one-DOF revolute
#: (bounded angle), continuous (unbounded angle, ``(cos, sin)`` in the configuration: nq = 2,
#: nv = 1) and prismatic.
_JOINT_KINDS = {
    f"JointModel{name}": kind
    for kind, names in (
        ("revolute", ("RX", "RY", "RZ", "RevoluteUnaligned")),
        ("continuous", ("RUBX", "RUBY", "RUBZ", "RevoluteUnboundedUnaligned")),
        ("prismatic", ("PX", "PY", "PZ", "PrismaticUnaligned")),
    )
    for name in names
}


def joint_ids(model: pin.Model) -> dict[str, int]:
    """Joint name -> Pinocchio joint id of a model's joints (the universe, id 0, left out)."""
    return {model.names[j]: j for j in range(1, model.njoints)}


def actuated_names(actuated: object) -> list[str]:
    """``actuated`` as a list of joint names: one name or a sequence of names."""
    if isinstance(actuated, str):
        return [actuated]
    if isinstance(actuated, (bytes, Mapping)) or not isinstance(actuated, Iterable):
        raise ActuationError(
            "actuated must be a joint name or a sequence of joint names, got "
            f"{type(actuated).__name__}: {actuated!r:.80}"
        )
    names = list(actuated)
    for i, j in enumerate(names):
        if not isinstance(j, str):
            raise ActuationError(
                f"actuated[{i}] must be a joint name (str), got {type(j).__name__}: {j!r:.80}"
            )
    return names


def movable_joints(model: pin.Model, source: str | None) -> dict[str, str]:
    """Joint name -> kind ("revolute", "continuous", "prismatic") of every joint of the
    model, in tree order, each checked to be one-DOF (A1).

    The kind comes from Pinocchio's joint type (``jm.shortname()``, the concrete class:
    nq = nv = 1 for revolute and prismatic joints, nq = 2, nv = 1 for continuous ones).
    """
    kinds: dict[str, str] = {}
    for jname, jid in joint_ids(model).items():
        jm = model.joints[jid]
        concrete = jm.extract()
        short = jm.shortname()  # the concrete type's name
        if isinstance(concrete, pin.JointModelMimic):
            raise URDFError(f"joint {jname!r} is a mimic joint: outside the class", source)
        if jm.nv != 1:
            free = isinstance(concrete, pin.JointModelFreeFlyer)
            why = "a free-flying base" if free else f"{jm.nv} DOF"
            raise URDFError(
                f"joint {jname!r} ({short}) has {why}: outside the class, which needs "
                "one-DOF revolute or prismatic joints actuated on their coordinate (A1)",
                source,
                joint=jname,
            )
        kind = _JOINT_KINDS.get(short)
        if kind is None:
            raise URDFError(
                f"joint {jname!r} ({short}) is neither revolute nor prismatic: outside the class",
                source,
                joint=jname,
            )
        kinds[jname] = kind
    if not kinds:
        raise URDFError("the robot has no movable joint", source)
    return kinds


def actuation(
    joint_names: Sequence[str], actuated: object
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(q_a, q_u): the actuated joints in the order given, the others in tree order."""
    act = actuated_names(actuated)
    if not act:
        raise ActuationError("the set of actuated joints is empty", joint_names)
    for i, j in enumerate(act):
        if j not in joint_names:
            raise ActuationError(f"unknown actuated joint {j!r}", joint_names)
        if j in act[:i]:
            raise ActuationError(f"actuated joint {j!r} is listed twice", joint_names)
    if len(act) == len(joint_names):
        raise ActuationError(
            f"every joint is actuated ({len(act)} of {len(act)}): the robot is fully "
            "actuated, not underactuated; leave at least one joint unactuated"
        )
    return tuple(act), tuple(j for j in joint_names if j not in act)


def gravity(value: object) -> FloatArray:
    """``gravity=``: 3 finite numbers [m/s^2]."""
    try:
        g = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        g = None
    if g is None or g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ConfigurationError(
            f"gravity must be 3 finite numbers [m/s^2] (e.g. (0, 0, -9.81)), got {value!r:.80}"
        )
    return g


def check_mass_matrix(
    mass_matrix: Callable[[FloatArray], FloatArray],
    box: tuple[FloatArray, FloatArray],
    names: Sequence[str],
    model: pin.Model,
    source: str | None,
) -> None:
    """Raise URDFError naming the joint and link whose inertia makes M singular: M(q) (paper
    order, coordinates ``names``) at q = 0 and at 4 seeded samples of ``box``, its smallest
    eigenvalue against :data:`MASS_MATRIX_RTOL` times its largest diagonal entry."""
    rng = np.random.default_rng(12345)
    for q in [np.zeros(len(names))] + [rng.uniform(*box) for _ in range(4)]:
        M = mass_matrix(q)
        scale = float(np.max(np.abs(np.diag(M))))
        w, V = np.linalg.eigh(M)
        if w[0] > MASS_MATRIX_RTOL * scale:
            continue
        jname = names[int(np.argmax(np.abs(V[:, 0])))]
        bodies = (f for f in model.frames if f.type == pin.FrameType.BODY)
        link = next((f.name for f in bodies if f.parentJoint == model.getJointId(jname)), "?")
        raise URDFError(
            f"the inertia matrix is singular (smallest eigenvalue {w[0]:.3g}, largest "
            f"diagonal {scale:.3g}) at q = {np.array2string(q, precision=3)}: the bodies "
            f"moved by joint {jname!r} (child link {link!r}) carry no mass or inertia "
            "along its axis",
            source,
            joint=jname,
            link=link,
        )


def check_models(model: object, visual_model: object) -> None:
    if not isinstance(model, pin.Model):
        raise ConfigurationError(
            f"model must be a pinocchio.Model, got {type(model).__name__}: {model!r:.60}"
        )
    if visual_model is not None and not isinstance(visual_model, pin.GeometryModel):
        raise ConfigurationError(
            "visual_model must be a pinocchio.GeometryModel or None, got "
            f"{type(visual_model).__name__}"
        )


def mesh_cap(value: object) -> int:
    """``max_mesh_bytes``: a positive whole number of bytes, or ``None`` for the default."""
    if value is None:
        return _meshes.MAX_MESH_BYTES
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ConfigurationError(
            f"max_mesh_bytes must be a positive whole number of bytes or None, got {value!r}"
        )
    return int(value)


def optional_text(name: str, value: object) -> str | None:
    if value is None or isinstance(value, str):
        return value
    raise ConfigurationError(
        f"{name} must be a str or None, got {type(value).__name__} {value!r:.60}"
    )


def texts(name: str, value: object, paths: bool = False) -> tuple[str, ...]:
    """A sequence of strings (or paths, with ``paths``) as a tuple of str."""
    accepted = (str, os.PathLike) if paths else (str,)
    what = "paths" if paths else "strings"
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise ConfigurationError(
            f"{name} must be a sequence of {what}, got {type(value).__name__} {value!r:.60}"
        )
    items = tuple(value)
    for i, x in enumerate(items):
        if not isinstance(x, accepted):
            raise ConfigurationError(
                f"{name}[{i}] must be one of the {what}, got {type(x).__name__} {x!r:.60}"
            )
    return tuple(str(x) for x in items)


def urdf_arguments(
    urdf: str | bytes | os.PathLike[str],
    actuated: Sequence[str] | None,
    package_dirs: Sequence[str | os.PathLike[str]],
    name: str | None,
    inertia_check: str,
) -> dict[str, Any]:
    """The keyword arguments of ``Robot(...)`` for a URDF (``Robot.from_urdf``): the model
    Pinocchio built from the checked document, the actuated joints (from the
    ``<transmission>`` elements in tree order when ``actuated`` is None), the text, the
    package directories (the file's own folder last), the name, source and load notes."""
    inertia_check = _urdf.check_inertia_option(inertia_check)
    xml, path = _urdf.read_urdf(urdf)
    source = path or _urdf.short_source(xml)
    info = _urdf.parse_urdf(xml, source, inertia_check)
    movable = [j for j, t in info.joint_types.items() if t != "fixed"]
    if actuated is None:
        if not info.transmission_joints:
            raise ActuationError(
                "no actuated joints given and the URDF has no <transmission> elements; "
                "pass actuated=[...]",
                movable,
            )
    else:
        actuated = actuated_names(actuated)
        for j in actuated:
            if info.joint_types.get(j) == "fixed":
                raise ActuationError(f"joint {j!r} is fixed and cannot be actuated", movable)
    model, messages = _urdf.build_model(info.xml, source)
    _urdf.check_model_inertias(model, info.inertials, messages, source)
    _urdf.check_model_joints(model, info, messages, source)
    if actuated is None:
        order = joint_ids(model)
        actuated = sorted(info.transmission_joints, key=lambda j: order.get(j, len(order)))
    dirs = list(texts("package_dirs", package_dirs, paths=True))
    if path is not None:
        dirs.append(str(Path(path).resolve().parent))
    return {
        "model": model,
        "actuated": actuated,
        "urdf_xml": xml,
        "package_dirs": dirs,
        "name": name or info.robot_name,
        "source": source,
        "load_notes": list(info.notes) + [f"Pinocchio: {m}" for m in messages],
    }


def example_robot_data(name: str) -> tuple[str, str]:
    """(URDF path, package directory) of an ``example-robot-data`` model by loader name."""
    try:
        from example_robot_data import robots_loader
    except ImportError as exc:  # pragma: no cover - declared dependency
        raise URDFError(
            "example-robot-data is not installed: pip install example-robot-data-loaders"
        ) from exc
    loaders = robots_loader.ROBOTS
    if name not in loaders:
        raise URDFError(
            f"unknown example-robot-data model {name!r}; available: " + ", ".join(sorted(loaders))
        )
    loader = loaders[name]
    if not loader.urdf_filename:
        raise URDFError(
            f"example-robot-data model {name!r} ships only as SDF "
            f"({loader.sdf_filename}); pidpbc_pin loads URDF",
            name,
        )
    if loader.free_flyer:
        raise URDFError(
            f"example-robot-data model {name!r} has a floating base (its loader adds a "
            "free-flyer root joint, 6 DOF, unactuated and not of the form A1-A4): outside "
            "the class of Romero et al. 2018",
            name,
            joint="root_joint",
        )
    rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    model_path = loader.model_path or robots_loader.getModelPath(rel)
    return os.path.join(model_path, rel), os.path.join(model_path, "..", "..")


def wrapper_models(wrapper: object) -> tuple[pin.Model, pin.GeometryModel | None]:
    """The model and visual model (None when it has none) of a ``pinocchio.RobotWrapper``."""
    model = getattr(wrapper, "model", None)
    if not isinstance(model, pin.Model):
        raise ConfigurationError(
            "wrapper must be a pinocchio.RobotWrapper (with a .model), got "
            f"{type(wrapper).__name__}"
        )
    visual = getattr(wrapper, "visual_model", None)
    return model, visual if isinstance(visual, pin.GeometryModel) else None


def visual_geometry(
    model: pin.Model,
    given: pin.GeometryModel | None,
    text: str | None,
    dirs: Sequence[str],
    max_bytes: int,
    source: str,
) -> tuple[pin.GeometryModel, _meshes.MeshFolder | None]:
    """The visual geometry (see ``Robot.visual_model``) and the private folder of its
    sanitised mesh copies: the caller's geometry sandboxed, or the URDF document's visuals
    (a missing mesh drawn as a primitive; every mesh replaced when Pinocchio cannot load
    them even so), or one primitive per body when there is neither."""
    if given is not None:
        folder = _meshes.MeshFolder()
        return _meshes.sandbox_geometry(given, dirs, folder.name, max_bytes, source), folder
    if text is None:
        return _urdf.primitive_geometry(model), None
    folder = _meshes.MeshFolder()
    text = _meshes.sandbox_visuals(text, list(dirs), folder.name, max_bytes, source)
    reason = ""
    for replace_all in (False, True):
        xml = _meshes.confine(text, folder.name, source, dirs, replace_all)
        try:
            with _urdf.captured_stderr():
                geometry = pin.buildGeomFromUrdfString(
                    model, xml, pin.GeometryType.VISUAL, package_dirs=list(dirs)
                )
            return geometry, folder
        except Exception as exc:  # Pinocchio/assimp: unreadable mesh, bad geometry
            reason = str(exc)
    warnings.warn(
        f"could not load the visual geometry ({reason}); drawn as one primitive per body "
        f"({source})",
        MeshNotFoundWarning,
        stacklevel=3,
    )
    return _urdf.primitive_geometry(model), folder


def declared_limits(xml: str, names: Sequence[str], attribute: str, source: str) -> FloatArray:
    """``<limit attribute=...>`` of the URDF document per coordinate of ``names``, its
    absolute value; inf where none is declared or the value is Pinocchio's "no limit"."""
    usable: dict[str, float] = {}
    for joint in _urdf.parse_xml(xml, source).findall("joint"):
        lim = joint.find("limit")
        val = None if lim is None else _urdf.declared_limit(lim.get(attribute), attribute)
        if val is not None and math.isfinite(val) and abs(val) < PINOCCHIO_NO_LIMIT:
            usable[joint.get("name", "")] = abs(val)
    return np.array([usable.get(c, np.inf) for c in names])
