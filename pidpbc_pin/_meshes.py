"""The mesh sandbox: which files a URDF's visuals may read, and sanitised copies of them.

A URDF names its visual meshes, and a mesh names further files: a COLLADA (``.dae``) its
images (``<image><init_from>``), an OBJ its materials (``mtllib``), a material its texture
maps (``map_Kd``, ``bump``...). Pinocchio's MeshCat visualiser base64-embeds every image a
COLLADA names, wherever it is, in the page :func:`pidpbc_pin.viz.meshcat.save_html` writes:
a URDF from elsewhere could copy any local file into a page meant to be shared. So every
file is resolved and checked here before Pinocchio or MeshCat sees it:

- **where**: a file is allowed only when its real path (symlinks resolved) lies inside one
  of the *roots*: the package directories given (``Robot.from_urdf(...,
  package_dirs=[...])``) and the folder of the URDF file itself. A URDF given as a string
  has no folder: only the package directories count (not the working directory).
  ``package://pkg/f`` is looked up as ``<root>/pkg/f``, a relative name as ``<root>/f``
  (a mesh's own references relative to the mesh's folder), ``file://`` and absolute paths as
  they are, ``ROS_PACKAGE_PATH`` too, but all of them only count when they end inside a root:
  absolute paths, ``file://``, ``../`` or ``package://../`` that lead outside, or a symlink
  that does, are refused. Other URL schemes (``http:``, ``data:``...) are refused.
- **what**: only regular files (never a FIFO or a device), at most ``max_bytes`` each
  (:data:`MAX_MESH_BYTES` unless given; the size is read with ``stat`` before any byte,
  so a huge sparse file costs nothing), meshes of the formats :data:`MESH_FORMATS`, and as
  textures only images recognised by their first bytes (:data:`IMAGE_MAGIC`: PNG, JPEG,
  GIF, BMP), whatever their name says.
- **how**: each allowed mesh is copied, with its allowed references, into a private
  temporary folder, the references rewritten to the copies and the refused ones removed
  (a COLLADA ``<image>``, an OBJ ``mtllib`` line, a material's map line); Pinocchio and
  MeshCat read only that folder, so a file changed after the check changes nothing.

A refused mesh is drawn as the primitive of its link's inertia (as a missing one is), a
refused reference is left out (the mesh is drawn without that texture or material); each
with a :class:`~pidpbc_pin.errors.MeshRefusedWarning` naming the file and the reason.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import stat
import tempfile
import urllib.parse
import warnings
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from . import _urdf
from .errors import MeshNotFoundWarning, MeshRefusedWarning

if TYPE_CHECKING:
    import pinocchio as pin

__all__ = [
    "IMAGE_MAGIC",
    "MAX_MESH_BYTES",
    "MESH_FORMATS",
    "MeshFolder",
    "MeshSandbox",
    "confine",
    "sandbox_geometry",
    "sandbox_visuals",
]

#: Largest mesh, material or texture file read [bytes] (64 MiB), unless
#: ``Robot.from_urdf(..., max_mesh_bytes=...)`` says otherwise. Checked with ``stat``
#: before the file is opened.
MAX_MESH_BYTES = 64 * 2**20

#: Mesh file formats the sandbox hands on (by suffix, any case): the three MeshCat draws
#: from the file (STL, COLLADA, OBJ) and PLY, which names no other file.
MESH_FORMATS = (".stl", ".dae", ".obj", ".ply")

#: First bytes of the image formats embedded as textures, and the suffix of their copies.
IMAGE_MAGIC: dict[bytes, str] = {
    b"\x89PNG\r\n\x1a\n": ".png",
    b"\xff\xd8\xff": ".jpg",
    b"GIF87a": ".gif",
    b"GIF89a": ".gif",
    b"BM": ".bmp",
}

#: Keywords of an OBJ material (``.mtl``) line that name a texture file (its last word).
_MTL_MAPS = re.compile(r"^\s*(map_\w+|bump|disp|decal|refl|norm)\s", re.IGNORECASE)
#: An OBJ line naming material files (``mtllib a.mtl b.mtl``).
_MTLLIB = re.compile(r"^\s*mtllib(?:\s|$)")
#: Open for reading without waiting (a FIFO swapped in after the check) or following a link.
_READ_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0)
_SCHEME = re.compile(r"^([a-zA-Z][a-zA-Z0-9+.-]*):")


class _Refused(Exception):
    """Why a file is not allowed (the message of the warning)."""


def _inside(real: str, roots: Sequence[str]) -> bool:
    return any(os.path.commonpath([real, root]) == root for root in roots)


class MeshSandbox:
    """Resolves, checks and copies mesh files into a private folder.

    Args:
        roots: the folders files may come from (package directories, the URDF's folder).
        folder: where the copies go (a fresh, private folder owned by the caller).
        max_bytes: largest file read [bytes].
        source: the URDF's file name or description, for the warnings.
    """

    def __init__(self, roots: Sequence[str], folder: str, max_bytes: int, source: str) -> None:
        self.roots = [os.path.realpath(r) for r in roots if os.path.isdir(r)]
        ros = os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)
        self.search = [*roots, *filter(None, ros)]  # where package:// and relative names look
        self.folder = folder
        self.max_bytes = int(max_bytes)
        self.source = source
        self._copies: dict[str, str] = {}  # real path of a mesh -> its copy

    # ------------------------------------------------------------------ resolving
    def _candidates(self, name: str, base: str | None) -> list[str]:
        """Paths a reference may mean: meshes of the URDF (``base`` None) are looked up in
        the roots (and ``ROS_PACKAGE_PATH``), a mesh's own references beside the mesh;
        the name as written and without surrounding blanks, a ``file://`` URL decoded and
        as written (every reading another loader might make)."""
        out: list[str] = []
        for variant in dict.fromkeys((name, name.strip())):
            paths = [variant]
            if variant.startswith("file://"):
                decoded = urllib.parse.unquote(urllib.parse.urlsplit(variant).path)
                paths = list(dict.fromkeys((decoded, variant[len("file://") :])))
            out += [cand for path in paths for cand in self._plain(path, base)]
        return list(dict.fromkeys(out))

    def _plain(self, name: str, base: str | None) -> list[str]:
        if name.startswith("package://"):
            return [os.path.join(d, name.removeprefix("package://")) for d in self.search]
        if (scheme := _SCHEME.match(name)) and not re.match(r"^[a-zA-Z]:[\\/]", name):
            raise _Refused(f"the URL scheme {scheme.group(1)!r} is not read")
        if os.path.isabs(name):
            return [name]
        if base is not None:
            return [os.path.join(base, urllib.parse.unquote(name))]
        return [os.path.join(d, name) for d in self.search]

    def resolve(self, name: str, base: str | None = None) -> str | None:
        """The real path of the first allowed candidate of ``name``; ``None`` when no
        candidate exists at all.

        Raises:
            _Refused: a candidate exists but none is allowed (outside the roots, not a
                regular file, too large), or a URL scheme other than ``file://``.
        """
        # a missing candidate, or a dangling link, has nothing to read
        found = [os.path.realpath(c) for c in self._candidates(name, base) if os.path.exists(c)]
        for real in (r for r in found if _inside(r, self.roots)):  # the first one decides
            self.check_file(real)
            return real
        if not found:
            return None
        roots = ", ".join(self.roots) or "none: pass package_dirs=[...]"
        raise _Refused(f"it resolves to {found[0]!r}, outside the allowed folders ({roots})")

    def check_file(self, real: str, st: os.stat_result | None = None) -> None:
        """Refuse ``real`` unless a regular file of at most ``max_bytes``, judged by ``st``
        (default: its ``stat``; nothing is opened: a huge sparse file costs one system
        call)."""
        st = os.stat(real) if st is None else st
        if not stat.S_ISREG(st.st_mode):
            raise _Refused(f"{real!r} is not a regular file")
        if st.st_size > self.max_bytes:
            raise _Refused(
                f"{real!r} has {st.st_size} bytes, more than max_mesh_bytes = {self.max_bytes}"
            )

    def _read(self, real: str) -> bytes:
        """The file's bytes, at most ``max_bytes`` (it may have changed since the check)."""
        try:
            fd = os.open(real, _READ_FLAGS)
        except OSError as exc:
            raise _Refused(f"{real!r} cannot be read ({exc.strerror or exc})") from exc
        with os.fdopen(fd, "rb") as f:
            self.check_file(real, os.fstat(f.fileno()))  # what was opened, not the name
            data = f.read(self.max_bytes + 1)
        if len(data) > self.max_bytes:
            raise _Refused(f"{real!r} has more than max_mesh_bytes = {self.max_bytes} bytes")
        return data

    def new_dir(self) -> str:
        """A fresh sub-folder (mode 0o700) for one mesh and the files it names."""
        return tempfile.mkdtemp(prefix="mesh", dir=self.folder)

    def warn(self, what: str, name: str, owner: str, reason: str, instead: str) -> None:
        warnings.warn(
            MeshRefusedWarning(what, name, owner, reason, instead, self.source),
            stacklevel=5,
        )

    # ------------------------------------------------------------------ meshes
    def copy(self, real: str, owner: str) -> str:
        """The path of the sanitised copy of the mesh file ``real`` (its references
        resolved beside it, within the roots), refused unless of a format of
        :data:`MESH_FORMATS`."""
        suffix = os.path.splitext(real)[1].lower()
        if suffix not in MESH_FORMATS:
            raise _Refused(
                f"{real!r}: the format {suffix or '(no suffix)'!r} is not one of {MESH_FORMATS}"
            )
        if real in self._copies:
            return self._copies[real]
        data = self._read(real)
        where = self.new_dir()
        rewrite = {".dae": self._collada, ".obj": self._obj}.get(suffix)
        if rewrite is not None:  # the files it names copied beside it
            data = rewrite(data, os.path.dirname(real), where, owner)
        copy = os.path.join(where, "mesh" + suffix)
        Path(copy).write_bytes(data)
        self._copies[real] = copy
        return copy

    def texture(self, name: str, base: str | None, where: str, owner: str) -> str | None:
        """The file name (in ``where``) of the copy of the image ``name``, or ``None``
        (refused, with a warning). ``base`` None: a reference of the URDF itself."""
        try:
            real, data = self._fetch(name, base)
            suffix = next((s for m, s in IMAGE_MAGIC.items() if data.startswith(m)), None)
            if suffix is None:
                raise _Refused(f"{real!r} is not a PNG, JPEG, GIF or BMP image")
        except _Refused as exc:
            self.warn("texture", name, owner, str(exc), "left out")
            return None
        copy = f"texture{len(os.listdir(where)):03d}{suffix}"
        Path(where, copy).write_bytes(data)
        return copy

    def _fetch(self, name: str, base: str | None) -> tuple[str, bytes]:
        """(real path, bytes) of the allowed file ``name`` refers to (else ``_Refused``)."""
        real = self.resolve(name, base)
        if real is None:
            raise _Refused("no such file")
        return real, self._read(real)

    def _collada(self, data: bytes, base: str, where: str, owner: str) -> bytes:
        """The COLLADA text with each image file copied or its reference removed.

        An image reference is any element whose tag contains ``init_from`` (the test
        Pinocchio's loader applies) inside an ``<image>`` or a ``<library_images>``: its
        text (or, in COLLADA 1.5, its ``<ref>``'s) names the file. An ``<init_from>`` of an
        effect's ``<surface>`` names an image by id, not a file, and is kept.
        """
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise _Refused(f"not a readable COLLADA document ({exc})") from exc
        parents = {child: parent for parent in root.iter() for child in parent}
        holders = [e for e in root.iter() if _local(e.tag) in ("image", "library_images")]
        inside = {e for h in holders for e in h.iter() if e is not h}
        refs = [e for e in root.iter() if e in inside and "init_from" in _local(e.tag)]
        for init in refs:
            holder = next((c for c in init if _local(c.tag) == "ref"), init)  # COLLADA 1.5 <ref>
            name = (holder.text or "").strip()
            copy = self.texture(name, base, where, owner) if name else None
            parent = parents[init]
            if copy is None:
                with contextlib.suppress(ValueError):  # already gone with an outer element
                    parent.remove(init)
                    if _local(parent.tag) == "image" and parent in parents:
                        parents[parent].remove(parent)  # an image without its file
            else:
                del init[:]  # a COLLADA 1.5 <ref>
                init.text = copy
        namespace = _urdf.strip_default_namespace(root)
        if namespace is not None:  # written as the default namespace, as it came
            root.set("xmlns", namespace)
        return ET.tostring(root, encoding="utf-8")

    def _obj(self, data: bytes, base: str, where: str, owner: str) -> bytes:
        """The OBJ text with each ``mtllib`` copied (and sanitised) or its line removed."""

        def mtllib(line: str) -> str:
            copies = [self._material(name, base, where, owner) for name in line.split()[1:]]
            names = [c for c in copies if c is not None]
            return "mtllib " + " ".join(names) + "\n" if names else ""

        return _rewritten(data, _MTLLIB, mtllib).encode("latin-1")

    def _material(self, name: str, base: str, where: str, owner: str) -> str | None:
        try:
            real, data = self._fetch(name, base)
        except _Refused as exc:
            self.warn("material", name, owner, str(exc), "left out")
            return None

        def texture_map(line: str) -> str:
            head, _, image = line.rstrip("\r\n").rpartition(" ")
            copy = self.texture(image, os.path.dirname(real), where, f"material {name!r}")
            return "" if copy is None else f"{head} {copy}\n"

        copy = f"material{len(os.listdir(where)):03d}.mtl"
        Path(where, copy).write_text(_rewritten(data, _MTL_MAPS, texture_map), encoding="latin-1")
        return copy


def _rewritten(data: bytes, pattern: re.Pattern[str], rewrite: Callable[[str], str]) -> str:
    """The Latin-1 text of ``data`` with each line that ``pattern`` matches replaced by
    ``rewrite(line)`` (``""``: left out)."""
    lines = data.decode("latin-1").splitlines(keepends=True)
    return "".join(rewrite(line) if pattern.match(line) else line for line in lines)


def _local(tag: object) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def sandbox_visuals(
    xml: str, roots: Sequence[str], folder: str, max_bytes: int, source: str
) -> str:
    """The URDF text with every visual mesh that exists replaced by its sanitised copy in
    ``folder`` (an absolute path), or, when refused, by the primitive of its link's inertia,
    with a :class:`~pidpbc_pin.errors.MeshRefusedWarning`. Meshes that exist nowhere are
    left as they are (:func:`confine` draws and reports them)."""
    root = ET.fromstring(xml)
    box = MeshSandbox(roots, folder, max_bytes, source)
    for link, visual, geom, mesh in _urdf.visual_meshes(root):
        lname = link.get("name", "?")
        name = mesh.get("filename", "")
        try:  # a mesh that exists nowhere is left to confine()
            real = box.resolve(name)
            copy = None if real is None else box.copy(real, f"mesh {name!r} (link {lname!r})")
        except (_Refused, OSError) as exc:
            box.warn("mesh", name, f"link {lname!r}", str(exc), "drawn as a primitive")
            _urdf.to_primitive(link, visual, geom, source)
            continue
        if copy is not None:
            mesh.set("filename", copy)
    _urdf_textures(root, box)
    return ET.tostring(root, encoding="unicode")


def confine(
    xml: str, folder: str, source: str, dirs: Sequence[str] = (), replace_all: bool = False
) -> str:
    """The URDF text with every visual mesh that is not a sanitised copy in ``folder``
    (every mesh when ``replace_all``: Pinocchio could not load them) replaced by the
    primitive of its link's inertia, with one :class:`~pidpbc_pin.errors.MeshNotFoundWarning`
    naming the files: the last word before Pinocchio reads the text. After
    :func:`sandbox_visuals` the meshes outside ``folder`` are those that exist nowhere
    (``dirs``: the package directories searched, for the message)."""
    root = ET.fromstring(xml)
    inside = os.path.realpath(folder)
    replaced: list[str] = []
    for link, visual, geom, mesh in _urdf.visual_meshes(root):
        name = mesh.get("filename", "")
        if not replace_all and os.path.isabs(name) and _inside(os.path.realpath(name), [inside]):
            continue
        _urdf.to_primitive(link, visual, geom, source)
        replaced.append(f"{name!r} (link {link.get('name', '?')!r})")
    if not replaced:
        return xml
    what = "could not be loaded" if replace_all else "not found"
    searched = ", ".join(dirs) if dirs else "no package directories"
    warnings.warn(
        f"{len(replaced)} visual mesh(es) {what}: {', '.join(replaced)}; searched {searched}; "
        "drawn as boxes (or spheres) with the links' inertias instead. Pass "
        f"package_dirs=[...] to Robot.from_urdf to find them ({source})",
        MeshNotFoundWarning,
        stacklevel=4,
    )
    return ET.tostring(root, encoding="unicode")


def _urdf_textures(root: ET.Element, box: MeshSandbox) -> None:
    """Copy (or remove, with a warning) each ``<material><texture filename>`` of the URDF,
    at the top level and in the visuals."""
    for material in root.findall("material") + root.findall("link/visual/material"):
        for texture in material.findall("texture"):
            name = texture.get("filename", "")
            owner = f"material {material.get('name', '?')!r}"
            where = box.new_dir()
            copy = box.texture(name, None, where, owner) if name else None
            if copy is None:
                material.remove(texture)
            else:
                texture.set("filename", os.path.join(where, copy))


def sandbox_geometry(
    gmodel: pin.GeometryModel, roots: Sequence[str], folder: str, max_bytes: int, source: str
) -> pin.GeometryModel:
    """A copy of a visual ``pin.GeometryModel`` built by the caller (``Robot.from_model``,
    a ``RobotWrapper``) whose mesh files MeshCat would read point to sanitised copies:
    each mesh may stay where it is (the caller named it), but the files it names must lie
    beside it or in ``roots``, and it must be a regular file of at most ``max_bytes``. A
    refused one loses its file (MeshCat draws the loaded geometry itself, untextured),
    with a :class:`~pidpbc_pin.errors.MeshRefusedWarning`. A model without mesh files is
    returned as it is."""

    def read_by_meshcat(obj: pin.GeometryObject) -> bool:
        return os.path.splitext(obj.meshPath)[1].lower() in (".dae", ".obj", ".stl")

    if not any(map(read_by_meshcat, gmodel.geometryObjects)):
        return gmodel  # primitives or loaded geometry only: nothing is read from a file
    out = gmodel.copy()
    for obj in filter(read_by_meshcat, out.geometryObjects):
        path = obj.meshPath
        real = os.path.realpath(path)
        box = MeshSandbox([*roots, os.path.dirname(real)], folder, max_bytes, source)
        try:
            box.check_file(real)
            obj.meshPath = box.copy(real, f"geometry {obj.name!r}")
        except (_Refused, OSError) as exc:
            box.warn("mesh", path, f"geometry {obj.name!r}", str(exc), "drawn from its geometry")
            obj.meshPath = ""
    return out


class MeshFolder:
    """A private temporary folder (mode 0o700) for the copies, removed with the object
    (or at the interpreter's exit), without a ``ResourceWarning``.

    Attributes:
        name: the folder's path.
    """

    def __init__(self) -> None:
        self.name = tempfile.mkdtemp(prefix="pidpbc-meshes-")
        weakref.finalize(self, shutil.rmtree, self.name, ignore_errors=True)


def resolve_mesh(
    name: str, roots: Sequence[str], max_bytes: int, source: str
) -> tuple[str | None, str | None]:
    """Where a URDF mesh reference may be read from, for a consumer that reads the file
    itself (MuJoCo's compiler): ``(real path, None)`` for an allowed file (inside ``roots``,
    symlinks resolved, a regular file of at most ``max_bytes``), ``(None, reason)`` for a
    refused one, ``(None, None)`` when no candidate exists."""
    try:
        return MeshSandbox(roots, "", max_bytes, source).resolve(name), None
    except _Refused as exc:
        return None, str(exc)
