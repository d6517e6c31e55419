"""URDF text as real files have it: decoding, normalisation, validation, Pinocchio's messages.

Used by :class:`~pidpbc_pin.robot.Robot`; nothing here is public API. The steps, in order:

1. **Decoding** (:func:`read_urdf`): bytes are decoded the way the XML specification says
   (appendix F): a byte-order mark (UTF-8, UTF-16 LE/BE, UTF-32) wins, then the
   ``encoding`` of the XML declaration, then UTF-8. A file that is not text (NUL bytes, or
   bytes that are not valid in the declared encoding) is a :class:`URDFError`.
2. **Normalisation** (:func:`normalise`): the file is parsed once, and that parse is the one
   document both the checks and Pinocchio read. XML entities declared in a DOCTYPE are
   expanded (Pinocchio's parser reads no DTD and would drop an ``<inertial>`` whose values
   are entities), with a note; external entities (``SYSTEM``/``PUBLIC``) and entity bombs
   are a :class:`URDFError`. The XML declaration is dropped (Pinocchio gets
   UTF-8 text), a default XML namespace (``<robot xmlns="...">``, as Drake writes) is
   removed from the element names, and a parent link named ``world`` that the file never
   declares (Drake's and others' convention) is added as an empty link, i.e. the fixed
   world frame. Details that play no part in the dynamics but that urdfdom refuses are
   mended in the text handed to Pinocchio: a ``<material>`` without a name (Drake's models)
   gets an internal one (:data:`UNNAMED_MATERIAL_PREFIX`); a
   prismatic or revolute joint without ``<limit>`` is unbounded (a ``<limit>`` of
   :data:`NO_LIMIT_TEXT` on every side is written); a negative ``effort`` or ``velocity``
   (a placeholder some files use) is taken as undeclared, i.e. no limit. Each change is
   recorded in a note (``Robot.load_notes``).
3. **Validation**: unexpanded xacro, every inertial (finite numbers, positive mass for a
   body that carries inertia, a positive semi-definite tensor whose principal moments
   satisfy the triangle inequality, up to :data:`INERTIA_RTOL`), every joint (finite
   origin, finite nonzero axis, numeric limits with lower <= upper), each a
   :class:`URDFError` naming the link or joint and the value. Links fixed to their parent
   (sensor frames, covers) are merged into it by Pinocchio: a massless one is accepted as it
   is, a non-physical tensor there is a note, not an error. On a moving link a non-physical
   tensor is an error unless the caller passes ``inertia_check="warn"`` (an
   :class:`InertiaWarning` and a note) or ``"off"`` (a note): planar models often give the
   axes they never turn about numbers no rigid body has.
4. **Pinocchio** (:func:`build_model`): urdfdom prints its reasons on the C ``stderr``
   only; file descriptor 2 is redirected to a temporary file around the parse so they go
   into the exception (or into the notes when the model loads anyway). Its body inertias
   and joint placements are then compared with those the checks read
   (:func:`check_model_inertias`, :func:`check_model_joints`): an ``<inertial>`` or a joint
   it could not parse is an error, never a silent other robot.

Visual geometry (:func:`to_primitive`): a mesh file that cannot be found or is refused
(:mod:`pidpbc_pin._meshes`) is replaced by a box with the principal moments of the link's
inertial (or a sphere for a point mass), so that drawing a robot never fails after a
simulation ran.
"""

from __future__ import annotations

import codecs
import contextlib
import functools
import inspect
import itertools
import math
import os
import re
import sys
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import coal
import numpy as np
import pinocchio as pin

from .errors import (
    ConfigurationError,
    InertiaWarning,
    URDFError,
    URDFFileNotFound,
)

if TYPE_CHECKING:
    from .protocols import FloatArray

#: Relative tolerance for CAD rounding in the inertia checks: a tensor is accepted when its
#: smallest principal moment is >= -INERTIA_RTOL times the largest and
#: I1 + I2 >= I3 - INERTIA_RTOL * I3 for the principal moments I1 <= I2 <= I3. Moments
#: printed with 4 significant digits carry relative errors up to 5e-4 each, so a thin rod
#: (I1 ~ 0, I2 = I3) rounded that way stays accepted.
INERTIA_RTOL = 1e-3

#: Density [kg/m^3] of the sphere drawn for a point mass whose mesh is missing (water).
PRIMITIVE_DENSITY = 1000.0

#: Prefix of the internal name given to a ``<material>`` without one (urdfdom needs a name;
#: its colour is kept), followed by a counter.
UNNAMED_MATERIAL_PREFIX = "pidpbc_unnamed_material_"

#: The value written for "no limit" into the text handed to Pinocchio (the largest float64,
#: Pinocchio's own default): a joint without ``<limit>``, a negative effort or velocity.
NO_LIMIT_TEXT = repr(sys.float_info.max)

#: Values of the ``inertia_check`` option: what a non-physical inertia tensor on a moving
#: link does (an error, an :class:`InertiaWarning` and a note, a note only).
INERTIA_CHECKS = ("error", "warn", "off")

#: Attributes of a ``<limit>``, each checked to be a number (or absent).
_LIMIT_KEYS = ("lower", "upper", "effort", "velocity")

#: Joint types whose ``<limit>`` urdfdom requires.
_LIMITED_TYPES = ("prismatic", "revolute")

_SUPPORTED_TYPES = {"revolute", "continuous", "prismatic", "fixed"}
_OUTSIDE_TYPES = {
    "floating": "a floating joint has 6 DOF (a free-flying base)",
    "planar": "a planar joint has 3 DOF",
    "spherical": "a spherical joint has 3 DOF",
}
#: Byte-order marks and the encodings they say (UTF-32's first: UTF-32 LE's starts with
#: UTF-16 LE's); they are removed before decoding.
_BOMS = {
    codecs.BOM_UTF32_LE: "utf-32-le",
    codecs.BOM_UTF32_BE: "utf-32-be",
    codecs.BOM_UTF8: "utf-8",
    codecs.BOM_UTF16_LE: "utf-16-le",
    codecs.BOM_UTF16_BE: "utf-16-be",
}
#: The first bytes ``<?`` of a UTF-16 file without a byte-order mark (kept).
_UNMARKED_UTF16 = {b"\x00<\x00?": "utf-16-be", b"<\x00?\x00": "utf-16-le"}
_DECLARATION = re.compile(r"^\s*<\?xml\b[^>]*\?>", re.S)
_DOCTYPE = re.compile(r"<!DOCTYPE\b", re.I)
_ROOT_START = re.compile(r"<robot\b")
_ENTITY = re.compile(r"<!ENTITY\s+(%\s+)?([^\s>]+)\s+(SYSTEM|PUBLIC)?", re.S)
_DECLARED_ENCODING = re.compile(rb"^\s*<\?xml\b[^>]*?\bencoding\s*=\s*[\"']([A-Za-z0-9._-]+)")
_XACRO_SUBST = re.compile(r"\$\{[^}]*\}|\$\((?:find|arg|env|optenv|eval|dirname|anon)\b")
_RUN_XACRO = "run xacro first (xacro in.urdf.xacro > out.urdf)"


#: The package's folder with a trailing separator: the prefix of its files' paths.
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


def caller_stacklevel() -> int:
    """The ``stacklevel`` that makes a warning issued by the calling function point at the
    first frame outside this package (the user's line, whichever constructor led here)."""
    level = 1
    frame = inspect.currentframe()
    frame = frame.f_back if frame is not None else None  # the function about to warn
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR):
        level += 1
        frame = frame.f_back
    return level


def short_source(urdf: str) -> str:
    return "URDF string" if "<" in urdf else urdf


# ---------------------------------------------------------------------------- decoding
def decode_xml_bytes(data: bytes, source: str) -> str:
    """Decode the bytes of an XML file as the XML specification says (BOM, declaration)."""
    bom = next((b for b in _BOMS if data.startswith(b)), b"")
    data = data[len(bom) :]
    encoding = _BOMS.get(bom) or next(
        (e for start, e in _UNMARKED_UTF16.items() if data.startswith(start)), None
    )
    if encoding is None:
        match = _DECLARED_ENCODING.match(data)
        encoding = match.group(1).decode("ascii") if match else "utf-8"
        if b"\x00" in data:
            raise URDFError(
                "the file is binary (it contains NUL bytes and no UTF-16/32 byte-order "
                "mark), not a URDF text file",
                source,
            )
        try:
            codec = codecs.lookup(encoding)
        except LookupError:
            why = f"the XML declaration names the unknown encoding {encoding!r}"
            raise URDFError(why, source) from None
        if codec.name.startswith(("utf-16", "utf-32")):
            # an ASCII-compatible file that declares UTF-16/32 without a byte-order mark
            # cannot be UTF-16/32 (its first bytes would be '<' and NUL): read it as UTF-8
            encoding = "utf-8"
    try:
        text = data.decode(encoding)
    except UnicodeDecodeError as exc:
        declared = "declared" if encoding != "utf-8" else "default (no declaration)"
        raise URDFError(
            f"the file is not valid {encoding} text (the {declared} encoding): byte "
            f"0x{data[exc.start]:02x} at offset {exc.start}; is it a binary file?",
            source,
        ) from exc
    if "\x00" in text:
        raise URDFError("the file is binary (it contains NUL characters), not XML", source)
    return text


def read_urdf(urdf: object) -> tuple[str, str | None]:
    """Return (xml_text, path or None). A string containing '<' is XML, else a path."""
    if isinstance(urdf, (bytes, bytearray)):
        return decode_xml_bytes(bytes(urdf), "URDF bytes"), None
    if isinstance(urdf, os.PathLike) or (isinstance(urdf, str) and "<" not in urdf):
        path = os.fsdecode(urdf)
        if os.path.isdir(path):
            raise URDFError(f"the URDF path {path!r} is a directory, not a file", path)
        if not os.path.isfile(path):
            raise URDFFileNotFound(path)
        with open(path, "rb") as f:
            return decode_xml_bytes(f.read(), path), path
    if not isinstance(urdf, str):
        raise URDFError(
            f"expected a URDF path, XML string or bytes, got {type(urdf).__name__}: {urdf!r:.60}"
        )
    if "\x00" in urdf:
        raise URDFError("the URDF string contains NUL characters: not XML text", "URDF string")
    return urdf, None


# ---------------------------------------------------------------------------- normalisation
@dataclass(frozen=True)
class UrdfInfo:
    """What the validation learnt from the file, and the text Pinocchio is given."""

    robot_name: str
    joint_types: dict[str, str]  # every joint, URDF order
    joint_parent: dict[str, str]
    transmission_joints: tuple[str, ...]
    xml: str  # normalised text, the one document Pinocchio is given
    notes: tuple[str, ...]
    inertials: dict[str, Inertial | None]  # every link's inertial as checked
    joint_origins: dict[str, tuple[FloatArray, FloatArray]]  # every joint's (xyz, rpy)


def _local(tag: str) -> tuple[str | None, str]:
    if tag.startswith("{"):
        ns, _, name = tag[1:].partition("}")
        return ns, name
    return None, tag


def _check_xacro(root: ET.Element, source: str) -> None:
    for el in root.iter():  # elements only: the parser keeps no comments
        ns, name = _local(el.tag)
        if ns and ns.rstrip("/#").endswith("xacro"):  # http://www.ros.org/wiki/xacro, ...
            why = f"the file contains the xacro element <xacro:{name}>: it is a xacro template"
            raise URDFError(f"{why}, not a URDF; {_RUN_XACRO}", source)
        values = [(f"attribute {k}={v!r}", v) for k, v in el.attrib.items()]
        for what, value in [*values, (f"the text {(el.text or '').strip()!r}", el.text or "")]:
            if _XACRO_SUBST.search(value):
                why = f"{what} of <{name}> is an unexpanded xacro expression"
                raise URDFError(f"{why}; {_RUN_XACRO}", source)


def _check_entities(text: str, source: str) -> list[str] | None:
    """Names of the internal entities the DOCTYPE declares (``None``: no DOCTYPE); external
    ones (SYSTEM, PUBLIC: another file's content) are a URDFError. Only the prolog (the text
    before ``<robot``, where a DOCTYPE must stand) is read."""
    root = _ROOT_START.search(text)
    prolog = text[: root.start()] if root else text
    if not _DOCTYPE.search(prolog):
        return None
    names = []
    for match in _ENTITY.finditer(prolog):
        if match.group(3):
            raise URDFError(
                f"the DOCTYPE declares the external XML entity {match.group(2)!r} "
                f"({match.group(3)}): another file's content, which is not read; write the "
                "values into the URDF (or expand it with xacro)",
                source,
            )
        names.append(("%" if match.group(1) else "") + match.group(2))
    return names


def parse_xml(text: str, source: str) -> ET.Element:
    """The root element of an XML text, or a URDFError naming the cause."""
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        if "unbound prefix" in str(exc) and re.search(r"<xacro:", text):
            why = "the file uses <xacro:...> elements: it is a xacro template, not a URDF"
            raise URDFError(f"{why}; {_RUN_XACRO}", source) from exc
        if "amplification" in str(exc):
            raise URDFError(
                f"the XML entities of the DOCTYPE expand far beyond the file's size (an entity "
                f"bomb; the XML parser stopped: {exc}); write the values as plain numbers",
                source,
            ) from exc
        raise URDFError(f"malformed XML: {exc}", source) from exc


def strip_default_namespace(root: ET.Element) -> str | None:
    """Remove the root's default XML namespace from the names of the tree, in place;
    returns it (``None`` when there is none)."""
    ns, name = _local(root.tag)
    if ns is None:
        return None
    prefix = "{" + ns + "}"
    for el in root.iter():
        el.tag = el.tag.removeprefix(prefix)
        for key in [k for k in el.attrib if k.startswith(prefix)]:
            el.attrib[key[len(prefix) :]] = el.attrib.pop(key)
    return ns


def normalise(text: str, source: str) -> tuple[ET.Element, str, list[str]]:
    """(root, text for Pinocchio, notes): declaration dropped, default namespace removed,
    an undeclared ``world`` parent link added."""
    notes: list[str] = []
    body = _DECLARATION.sub("", text.lstrip("\ufeff"), count=1)  # a BOM read as text, too
    entities = _check_entities(body, source)
    root = parse_xml(body, source)
    _check_xacro(root, source)
    if entities:
        notes.append(
            f"expanded the XML entities {', '.join(map(repr, entities))} declared in the "
            "DOCTYPE: Pinocchio is given the expanded document, the one the checks read"
        )
    ns = strip_default_namespace(root)
    if ns is not None:
        notes.append(f"removed the default XML namespace {ns!r} from the element names")
    if root.tag != "robot":
        raise URDFError(f"root element is <{root.tag}>, expected <robot>", source)
    users = [j.get("name") for j in root.findall("joint/parent[@link='world']/..")]
    if users and root.find("link[@name='world']") is None:
        root.insert(0, ET.Element("link", {"name": "world"}))
        notes.append(
            f"the parent link 'world' of joint(s) {', '.join(map(repr, users))} is not "
            'declared: added <link name="world"/>, the fixed world frame'
        )
    _name_materials(root, notes)
    _open_limits(root, notes)
    # each change has its note; the parse expanded the entities, and Pinocchio's parser reads
    # no DTD (it would drop an <inertial> whose values are entities): it gets that document
    changed = notes or entities is not None
    return root, ET.tostring(root, encoding="unicode") if changed else body, notes


def _name_materials(root: ET.Element, notes: list[str]) -> None:
    """Give every ``<material>`` without a ``name`` attribute an internal one, in place; a
    note names the links. An empty name (SolidWorks'
    ``name=""``) is left as it is: urdfdom takes it, colour and all."""
    taken = {m.get("name") for m in root.iter("material")}
    free = (n for k in itertools.count() if (n := f"{UNNAMED_MATERIAL_PREFIX}{k}") not in taken)
    owned = [("the robot", m) for m in root.findall("material")] + [
        (f"link {link.get('name', '?')!r}", m)
        for link in root.findall("link")
        for m in link.findall("visual/material")
    ]
    unnamed = [(label, m) for label, m in owned if m.get("name") is None]
    for _, mat in unnamed:
        mat.set("name", next(free))
    where = ", ".join(dict.fromkeys(label for label, _ in unnamed))
    if unnamed:
        notes.append(
            f"{len(unnamed)} <material> element(s) without a name (in {where}) accepted: given "
            f"internal names {UNNAMED_MATERIAL_PREFIX}N (colours kept); a material plays no "
            "part in the dynamics"
        )


def _as_float(raw: str | None) -> float:
    """``raw`` as a float; NaN when absent or not a number."""
    try:
        return float(raw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def declared_limit(raw: str | None, key: str) -> float | None:
    """The value of ``<limit key=raw>`` as the library reads it, or None when undeclared:
    absent, not a number (validation reports those), NaN, or an ``effort`` or ``velocity``
    that is negative or zero (placeholders for "no limit": CAD exporters write 0 where the
    user set nothing, and no actuator or joint has a bound of 0)."""
    val = _as_float(raw)
    return None if math.isnan(val) or (key in ("effort", "velocity") and val <= 0.0) else val


def _open_limits(root: ET.Element, notes: list[str]) -> None:
    """A prismatic or revolute joint without ``<limit>`` gets one of :data:`NO_LIMIT_TEXT`
    on every side (unbounded); a negative effort or velocity is replaced by
    :data:`NO_LIMIT_TEXT` (undeclared). In place, a note each."""
    unbounded: list[str] = []
    for joint in root.findall("joint"):
        jname = joint.get("name", "?")
        limit = joint.find("limit")
        if limit is None:
            if joint.get("type") in _LIMITED_TYPES:
                unlimited = dict.fromkeys(("upper", "effort", "velocity"), NO_LIMIT_TEXT)
                ET.SubElement(joint, "limit", {"lower": "-" + NO_LIMIT_TEXT, **unlimited})
                unbounded.append(f"{jname!r} ({joint.get('type')})")
            continue
        for key in ("effort", "velocity"):
            raw = limit.get(key)
            # a zero is undeclared too, without a note; not a number: validation names it
            if _as_float(raw) < 0.0:
                limit.set(key, NO_LIMIT_TEXT)
                notes.append(
                    f"joint {jname!r} declares a negative {key} limit {raw!r}: taken as "
                    f"undeclared (no {key} limit)"
                )
    if unbounded:
        notes.append(
            "joint(s) " + ", ".join(unbounded) + " declare no <limit>: taken as unbounded "
            "(no position, effort or velocity limit)"
        )


# ---------------------------------------------------------------------------- numbers
def _numbers(
    text: str | None, count: int, default: str, what: str, source: str, **where: str
) -> FloatArray:
    raw = default if text is None else text
    try:
        vals = [float(x) for x in raw.split()]
    except ValueError as exc:
        raise URDFError(f"{what} {raw!r} is not {count} numbers", source, **where) from exc
    if len(vals) != count:
        raise URDFError(
            f"{what} {raw!r} has {len(vals)} numbers; expected {count}", source, **where
        )
    arr = np.array(vals)
    if not np.all(np.isfinite(arr)):
        raise URDFError(f"{what} {raw!r} is not finite (NaN or inf)", source, **where)
    return arr


def _float(raw: str, message: str, source: str, **where: str) -> float:
    """``raw`` as a float, or a URDFError with ``message`` (naming the element and value)."""
    try:
        return float(raw)
    except ValueError as exc:
        raise URDFError(message, source, **where) from exc


def _origin(
    el: ET.Element | None, what: str, source: str, **where: str
) -> tuple[FloatArray, FloatArray]:
    if el is None:
        return np.zeros(3), np.zeros(3)
    xyz = _numbers(el.get("xyz"), 3, "0 0 0", f"{what} origin xyz", source, **where)
    rpy = _numbers(el.get("rpy"), 3, "0 0 0", f"{what} origin rpy", source, **where)
    return xyz, rpy


def rpy_matrix(rpy: FloatArray) -> FloatArray:
    """URDF rotation R = Rz(yaw) Ry(pitch) Rx(roll) of ``rpy`` = (roll, pitch, yaw) [rad]
    (written out: the shipped models' files are generated with it, to the last bit)."""
    r, p, y = rpy
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class Inertial:
    """A link's inertial: mass [kg], COM xyz [m] and tensor (3, 3) [kg m^2] in the link
    frame (``rotation`` is the inertial frame's orientation)."""

    mass: float
    com: FloatArray
    rotation: FloatArray
    inertia: FloatArray


#: Attributes of ``<inertia>`` and the entries (row, column) of the symmetric tensor they set.
_TENSOR_ENTRIES = {f"i{'xyz'[i]}{'xyz'[j]}": (i, j) for i in range(3) for j in range(i, 3)}


def read_inertial(link: ET.Element, source: str) -> Inertial | None:
    """The link's inertial, each number checked finite (URDFError naming link and value)."""
    name = link.get("name", "?")
    inertial = link.find("inertial")
    if inertial is None:
        return None
    xyz, rpy = _origin(inertial.find("origin"), f"link {name!r} inertial", source, link=name)
    raw = getattr(inertial.find("mass"), "attrib", {}).get("value", "0")
    mass = _float(raw, f"link {name!r} has a non-numeric mass {raw!r}", source, link=name)
    if not math.isfinite(mass) or mass < 0.0:
        why = f"link {name!r} has mass {mass}: a mass must be finite and >= 0"
        raise URDFError(why, source, link=name)
    tensor = np.zeros((3, 3))
    given = getattr(inertial.find("inertia"), "attrib", {})
    for k, (i, j) in _TENSOR_ENTRIES.items():
        raw = given.get(k, "0")
        val = _float(raw, f"link {name!r} has a non-numeric inertia {k}={raw!r}", source, link=name)
        if not math.isfinite(val):
            why = f"link {name!r} has a non-finite inertia {k}={raw!r}"
            raise URDFError(why, source, link=name)
        tensor[i, j] = tensor[j, i] = val
    return Inertial(mass, xyz, rpy_matrix(rpy), tensor)


def check_inertial(
    link: ET.Element,
    source: str,
    fixed: bool,
    notes: list[str],
    inertia_check: str,
) -> Inertial | None:
    """Physical validation of a link's inertial (module docstring, step 3).

    ``fixed``: the link hangs on a fixed joint (or is the root), so Pinocchio merges it into
    the body it is fixed to. A massless one (a sensor frame) is accepted whatever its tensor;
    a tensor that is not physical there (real descriptions carry such rounding on tiny
    links) is reported in ``notes`` instead of refused, and the merged bodies are checked
    through M(q) (``_loading.check_mass_matrix``). On a link moved by its own joint a
    violation (a negative moment, mass 0 with inertia, a tensor that is not positive
    semi-definite or breaks the triangle inequality) is what ``inertia_check`` says:
    ``"error"`` a :class:`URDFError` whose message names the option, ``"warn"`` an
    :class:`InertiaWarning` and a note, ``"off"`` a note. M(q) is checked either way.
    """
    name = link.get("name", "?")
    inl = read_inertial(link, source)
    if inl is None or not np.any(inl.inertia) or (inl.mass == 0.0 and fixed):
        return inl  # no inertial, no inertia, or a massless frame merged into its parent
    tensor = inl.inertia
    moments = "(ixx, iyy, izz = {:.6g}, {:.6g}, {:.6g})".format(*np.diag(tensor))
    if np.min(np.diag(tensor)) < 0.0 and not fixed:
        problem: str | None = (
            f"link {name!r} has a negative principal moment {moments}: not physical"
        )
    elif inl.mass == 0.0:
        problem = (
            f"link {name!r} has mass 0 but a nonzero inertia tensor {moments}: a body that "
            "carries inertia needs a positive mass"
        )
    else:
        problem = _tensor_problem(name, tensor)
    if problem is None:
        return inl
    if fixed:
        notes.append(f"{problem}; accepted because the link is fixed to its parent body")
        return inl
    if inertia_check == "error":
        raise URDFError(
            f"{problem}. If the file is known to carry this (a planar model whose unused "
            'axes have placeholder moments), load it with inertia_check="warn" '
            '(Robot.from_urdf(..., inertia_check="warn"), pidpbc ... --inertia-check warn)',
            source,
            link=name,
        )
    notes.append(f"{problem}; loaded anyway (inertia_check={inertia_check!r})")
    if inertia_check == "warn":
        warnings.warn(
            f"{problem}; loaded anyway because inertia_check='warn' ({source})",
            InertiaWarning,
            stacklevel=caller_stacklevel(),
        )
    return inl


def check_inertia_option(inertia_check: object) -> str:
    """``inertia_check`` as given, or a ConfigurationError naming the values allowed."""
    if not isinstance(inertia_check, str) or inertia_check not in INERTIA_CHECKS:
        raise ConfigurationError(
            f"inertia_check must be one of {', '.join(repr(c) for c in INERTIA_CHECKS)}, "
            f"got {inertia_check!r:.60}"
        )
    return inertia_check


def _tensor_problem(name: str, tensor: FloatArray) -> str | None:
    """Why an inertia tensor is not that of a rigid body (PSD, triangle inequality), or None."""
    w = np.linalg.eigvalsh(tensor)
    top = max(abs(float(w[-1])), 1e-300)
    if w[0] < -INERTIA_RTOL * top:
        return (
            f"link {name!r} has an inertia tensor that is not positive semi-definite: principal "
            f"moments {w[0]:.6g}, {w[1]:.6g}, {w[2]:.6g} kg m^2 (tolerance "
            f"{INERTIA_RTOL:g} of the largest)"
        )
    if w[0] + w[1] < w[2] * (1.0 - INERTIA_RTOL):
        return (
            f"link {name!r} has principal moments {w[0]:.6g}, {w[1]:.6g}, {w[2]:.6g} kg m^2 "
            f"that violate the triangle inequality I1 + I2 >= I3 ({w[0] + w[1]:.6g} < "
            f"{w[2]:.6g}, relative tolerance {INERTIA_RTOL:g}): no rigid body has them"
        )
    return None


def _limit_value(limit: ET.Element, key: str, jname: str, source: str) -> float | None:
    raw = limit.get(key)
    if raw is None:
        return None
    val = _float(raw, f"joint {jname!r} has a non-numeric limit {key}={raw!r}", source, joint=jname)
    if math.isnan(val):
        raise URDFError(f"joint {jname!r} has limit {key}={raw!r} (NaN)", source, joint=jname)
    return val


def _check_joint(
    joint: ET.Element, links: set[str], source: str
) -> tuple[str, str, str, str, tuple[FloatArray, FloatArray]]:
    """(name, type, parent link, child link, origin (xyz [m], rpy [rad])) of a joint checked:
    named, its links declared, one DOF of a supported type, no mimic; a finite origin, a
    finite nonzero axis, numeric limits with lower <= upper."""
    jname = joint.get("name")
    if not jname:
        raise URDFError("a <joint> has no name attribute", source)

    def bad(why: str, link: str | None = None) -> URDFError:  # the error naming the joint
        return URDFError(f"joint {jname!r} {why}", source, joint=jname, link=link)

    jtype = joint.get("type", "")
    ends: list[str] = []
    for role in ("parent", "child"):
        lname = getattr(joint.find(role), "attrib", {}).get("link")
        if lname is None:
            raise bad(f"has no <{role} link=...>")
        ends.append(lname)
        if lname not in links:
            raise bad(f"names {role} link {lname!r}, which does not exist", lname)
    plink, clink = ends
    if jtype in _OUTSIDE_TYPES:
        raise bad(
            f"is of type {jtype!r}: {_OUTSIDE_TYPES[jtype]}; the PID-PBC class needs one-DOF "
            "joints whose actuators act on joint coordinates (A1)"
        )
    if jtype not in _SUPPORTED_TYPES:
        raise bad(
            f"has unknown type {jtype!r}; expected one of {', '.join(sorted(_SUPPORTED_TYPES))}"
        )
    if joint.find("mimic") is not None:
        raise bad(
            "is a mimic joint: it couples coordinates by a constraint, which is outside the "
            "class of Romero et al. 2018 (independent coordinates)"
        )
    origin = _origin(joint.find("origin"), f"joint {jname!r}", source, joint=jname)
    axis_el = joint.find("axis")
    if axis_el is not None and jtype != "fixed":
        axis = _numbers(
            axis_el.get("xyz"), 3, "1 0 0", f"joint {jname!r} axis xyz", source, joint=jname
        )
        if not np.any(axis):
            raise bad(f"has the zero axis {axis_el.get('xyz')!r}")
    limit = joint.find("limit")
    if limit is not None:
        lo, hi, _, _ = (_limit_value(limit, k, jname, source) for k in _LIMIT_KEYS)
        if lo is not None and hi is not None and lo > hi:
            raise bad(
                f"has limits lower={limit.get('lower')} > upper={limit.get('upper')}; expected "
                "lower <= upper"
            )
    return jname, jtype, plink, clink, origin


def parse_urdf(text: str, source: str, inertia_check: str = "error") -> UrdfInfo:
    """Normalise and validate the URDF before Pinocchio sees it, with errors naming the cause
    (``inertia_check``: see :func:`check_inertial`)."""
    inertia_check = check_inertia_option(inertia_check)
    root, xml, notes = normalise(text, source)
    links = {link.get("name", ""): link for link in root.findall("link")}
    if "" in links:
        raise URDFError("a <link> has no name attribute", source)
    if not links:
        raise URDFError("the URDF has no <link>", source)
    joints = [_check_joint(joint, set(links), source) for joint in root.findall("joint")]
    types = {jname: jtype for jname, jtype, _, _, _ in joints}
    parents = {jname: plink for jname, _, plink, _, _ in joints}
    origins = {jname: origin for jname, _, _, _, origin in joints}
    moved = {clink for _, jtype, _, clink, _ in joints if jtype != "fixed"}  # by their own joint
    inertials = {
        lname: check_inertial(link, source, lname not in moved, notes, inertia_check)
        for lname, link in links.items()
    }
    trans = tuple(j.get("name", "") for j in root.findall("transmission/joint") if j.get("name"))
    name = root.get("name", "robot")
    return UrdfInfo(name, types, parents, trans, xml, tuple(notes), inertials, origins)


# ---------------------------------------------------------------------------- Pinocchio
@contextlib.contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Redirect file descriptor 2 (C ``stderr``) to a temporary file; the list receives the
    text written there. Process-wide while active (as is any C library's stderr)."""
    out: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield out
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", errors="replace"))


def pinocchio_messages(text: str) -> list[str]:
    """urdfdom's 'Error: ...' / 'Warning: ...' lines, without the source locations."""
    lines = [line.strip() for line in text.splitlines()]
    msgs = [re.sub(r"^(Error|Warning|Info|Debug):\s*", "", x) for x in lines if x[:7] != "at line"]
    return list(dict.fromkeys(m for m in msgs if m))


def build_model(xml: str, source: str) -> tuple[pin.Model, list[str]]:
    """``pin.buildModelFromXML`` with urdfdom's messages captured: (model, messages)."""
    try:
        with captured_stderr() as cap:  # its text is in cap once the block is left
            model = pin.buildModelFromXML(xml)
    except Exception as exc:  # Pinocchio/urdfdom raise RuntimeError or ValueError
        msgs = pinocchio_messages("".join(cap))
        why = "; ".join(msgs) if msgs else str(exc)
        raise URDFError(f"Pinocchio could not build the model: {why}", source) from exc
    return model, pinocchio_messages("".join(cap))


def _said(messages: Sequence[str]) -> str:
    return "; ".join(messages) if messages else "no message"


def _vec(x: object) -> str:
    return np.array2string(np.asarray(x), precision=4)


#: Relative tolerance of :func:`check_model_inertias`: the same numbers of the same text,
#: moved through fixed-joint placements in float64, agree to ~1e-15.
SAME_INERTIA_RTOL = 1e-9


def check_model_inertias(
    model: pin.Model,
    inertials: dict[str, Inertial | None],
    messages: Sequence[str],
    source: str,
) -> None:
    """Raise a URDFError unless Pinocchio's body inertias are those the checks read.

    Each link's inertial (mass m, centre of mass c, tensor R I R^T in the link frame) is
    moved into the frame of the joint Pinocchio attaches the link to (fixed links are
    merged) and summed per joint; every joint's spatial inertia (6, 6) must match
    ``model.inertias`` to :data:`SAME_INERTIA_RTOL` of the largest entry. A mismatch means
    Pinocchio read another robot (an ``<inertial>`` it could not parse and dropped): an
    error naming the joint, the masses and urdfdom's messages, never a silent other robot.
    """
    expected = [pin.Inertia.Zero() for _ in range(model.njoints)]
    links: dict[int, list[str]] = {j: [] for j in range(model.njoints)}
    for lname, inl in inertials.items():
        if inl is None or (inl.mass == 0.0 and not np.any(inl.inertia)):
            continue
        if not model.existFrame(lname, pin.FrameType.BODY):
            raise URDFError(
                f"Pinocchio's model has no body for link {lname!r}, which carries mass "
                f"{inl.mass:g} kg in the file",
                source,
                link=lname,
            )
        frame = model.frames[model.getFrameId(lname, pin.FrameType.BODY)]
        tensor = inl.rotation @ inl.inertia @ inl.rotation.T
        body = pin.Inertia(inl.mass, inl.com, 0.5 * (tensor + tensor.T))
        expected[frame.parentJoint] = expected[frame.parentJoint] + frame.placement.act(body)
        links[frame.parentJoint].append(lname)
    scale = max(1e-300, float(np.max(np.abs([i.matrix() for i in (*expected, *model.inertias)]))))
    for j in range(model.njoints):
        got, want = model.inertias[j], expected[j]
        if np.max(np.abs(got.matrix() - want.matrix())) <= SAME_INERTIA_RTOL * scale:
            continue
        where = ", ".join(repr(n) for n in links[j]) or "none with an inertial"
        raise URDFError(
            f"Pinocchio read other inertial values than the file's checks for the body of "
            f"joint {model.names[j]!r} (links {where}): mass {float(got.mass):.6g} kg, "
            f"centre of mass {_vec(got.lever)} in Pinocchio's model, mass "
            f"{float(want.mass):.6g} kg, centre of mass {_vec(want.lever)} in the file; it "
            f"could not parse an <inertial> (urdfdom: {_said(messages)}): write its values as "
            "plain numbers",
            source,
            joint=str(model.names[j]),
        )


def check_model_joints(
    model: pin.Model, info: UrdfInfo, messages: Sequence[str], source: str
) -> None:
    """Raise a URDFError unless Pinocchio placed every movable joint where the checks read
    it: on the body its parent link belongs to, at that link's frame composed with the
    joint's ``<origin>`` (to :data:`SAME_INERTIA_RTOL` of the largest translation, 1 m at
    least, and of 1 in the rotation)."""
    scale = max([1.0] + [float(np.max(np.abs(xyz))) for xyz, _ in info.joint_origins.values()])
    said = _said(messages)
    for jname in (j for j, t in info.joint_types.items() if t != "fixed"):
        plink = info.joint_parent[jname]
        bad = functools.partial(URDFError, source=source, joint=jname)
        if not model.existJointName(jname) or not model.existFrame(plink, pin.FrameType.BODY):
            raise bad(
                f"Pinocchio's model has no joint {jname!r} on link {plink!r} although the file "
                f"declares it (urdfdom: {said})"
            )
        jid = model.getJointId(jname)
        frame = model.frames[model.getFrameId(plink, pin.FrameType.BODY)]
        xyz, rpy = info.joint_origins[jname]
        want = frame.placement * pin.SE3(rpy_matrix(rpy), xyz)
        got = model.jointPlacements[jid]
        if not (
            model.parents[jid] == frame.parentJoint
            and np.max(np.abs(got.translation - want.translation)) <= SAME_INERTIA_RTOL * scale
            and np.max(np.abs(got.rotation - want.rotation)) <= SAME_INERTIA_RTOL
        ):
            raise bad(
                f"Pinocchio placed joint {jname!r} elsewhere than the file's checks read it: "
                f"at {_vec(got.translation)} on the body of joint "
                f"{model.names[model.parents[jid]]!r} in Pinocchio's model, at "
                f"{_vec(want.translation)} on the body of joint "
                f"{model.names[frame.parentJoint]!r} in the file (urdfdom: {said})"
            )


# ---------------------------------------------------------------------------- visuals
def primitive_shape(mass: float, inertia: FloatArray) -> tuple[str, FloatArray, FloatArray]:
    """(kind, sizes, R) of a shape with the given mass [kg] and inertia [kg m^2] about its COM.

    A solid box of the same principal moments, sides
    :math:`a_i = \\sqrt{6 (I_j + I_k - I_i) / m}` along the principal axes R (sides floored
    at 2 % of the longest, so that a rod is drawn); a point mass (zero tensor) is a sphere of
    density :data:`PRIMITIVE_DENSITY`; no mass: a sphere of 1 cm.
    """
    if not (mass > 0.0):
        return "sphere", np.array([0.01]), np.eye(3)
    w, R = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(R) < 0:
        R[:, 0] = -R[:, 0]
    sides = np.sqrt(np.maximum(6.0 * (w.sum() - 2.0 * w) / mass, 0.0))
    if not np.any(sides > 0.0) or not np.all(np.isfinite(sides)):
        radius = (3.0 * mass / (4.0 * math.pi * PRIMITIVE_DENSITY)) ** (1.0 / 3.0)
        return "sphere", np.array([radius]), np.eye(3)
    sides = np.maximum(sides, 0.02 * sides.max())
    return "box", sides, R


def visual_meshes(
    root: ET.Element,
) -> Iterator[tuple[ET.Element, ET.Element, ET.Element, ET.Element]]:
    """(link, visual, geometry, mesh) of every visual mesh of a URDF, in document order."""
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            geom = visual.find("geometry")
            mesh = geom.find("mesh") if geom is not None else None
            if geom is not None and mesh is not None:
                yield link, visual, geom, mesh


def to_primitive(link: ET.Element, visual: ET.Element, geom: ET.Element, source: str) -> None:
    """Replace a visual's geometry (and origin) by the primitive of its link's inertia: the
    one drawing of a mesh that is missing or refused (an unreadable inertial: no mass)."""
    inl = None
    with contextlib.suppress(URDFError):
        inl = read_inertial(link, source)
    inl = inl or Inertial(0.0, np.zeros(3), np.eye(3), np.zeros((3, 3)))
    kind, sizes, R = primitive_shape(inl.mass, inl.inertia)

    def text(values: FloatArray) -> str:  # numbers as URDF attributes write them, exactly
        return " ".join(repr(float(x)) for x in values)

    rpy = pin.rpy.matrixToRpy(inl.rotation @ R)
    origin = ET.Element("origin", {"xyz": text(inl.com), "rpy": text(rpy)})
    new_geom = ET.Element("geometry")
    ET.SubElement(new_geom, kind, {"size" if kind == "box" else "radius": text(sizes)})
    for old in visual.findall("origin") + [geom]:
        visual.remove(old)
    visual[0:0] = [origin, new_geom]


def primitive_geometry(model: pin.Model) -> pin.GeometryModel:
    """A visual ``pin.GeometryModel`` of one primitive per body, from ``model.inertias``."""
    gmodel = pin.GeometryModel()
    frames = enumerate(model.frames)  # the first frame of each joint (none: the universe's)
    first = {f.parentJoint: k for k, f in reversed(list(frames)) if f.type == pin.FrameType.JOINT}
    for jid in range(1, model.njoints):
        inertia = model.inertias[jid]
        kind, sizes, R = primitive_shape(float(inertia.mass), np.array(inertia.inertia))
        shape = coal.Box(*sizes) if kind == "box" else coal.Sphere(float(sizes[0]))
        placement = pin.SE3(R, np.array(inertia.lever))
        name = f"{model.names[jid]}_primitive"
        obj = pin.GeometryObject(name, jid, first.get(jid, 0), placement, shape)
        obj.meshColor = np.array([0.6, 0.6, 0.65, 1.0])
        gmodel.addGeometryObject(obj)
    return gmodel
