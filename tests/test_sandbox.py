"""The mesh sandbox: a URDF cannot copy local files into the shareable HTML.

Real files throughout: a URDF folder with a COLLADA mesh whose images name local files
(inside, ``../``, absolute, ``file://``, a symlink out, a text file named ``.png``), plain
meshes by absolute path, ``file://``, ``../``, ``package://../`` and symlinks out of and
into the folder, an OBJ whose materials name textures, a FIFO and a 1 GiB sparse STL. Each
refused file is named by a :class:`~pidpbc_pin.errors.MeshRefusedWarning`, drawn as a
primitive (a mesh) or left out (a texture), and never reaches the page.
"""

from __future__ import annotations

import base64
import os
import re
import struct
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import coal
import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _meshes
from pidpbc_pin.errors import ConfigurationError, MeshNotFoundWarning, MeshRefusedWarning

ROOT = Path(__file__).resolve().parents[1]
SECRET = b"-----BEGIN OPENSSH PRIVATE KEY-----\nb3BlbnNzaC1rZXktdjEAAAAA-secret\n"


# ---------------------------------------------------------------------------- files
def png(marker: bytes) -> bytes:
    """A valid 1x1 PNG carrying ``marker`` in a text chunk (so each image is unique)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00\xff\x00\x00")
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"tEXt", b"Comment\x00" + marker)
        + chunk(b"IDAT", idat)
        + chunk(b"IEND", b"")
    )


def stl() -> bytes:
    """A binary STL of one tetrahedron (4 faces), 0.1 m across."""
    v = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], dtype=np.float32)
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    out = b"tetrahedron".ljust(80, b" ") + struct.pack("<I", len(faces))
    for f in faces:
        out += struct.pack("<3f", 0, 0, 0) + v[list(f)].tobytes() + b"\0\0"
    return out


def collada(images: list[str], extra: str = "") -> str:
    """A COLLADA 1.4 triangle whose ``library_images`` names ``images`` (then ``extra``)."""
    entries = (
        "\n".join(
            f'<image id="img{k}" name="img{k}"><init_from>{name}</init_from></image>'
            for k, name in enumerate(images)
        )
        + extra
    )
    return f"""<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_images>{entries}</library_images>
  <library_geometries>
    <geometry id="tri" name="tri"><mesh>
      <source id="tri-pos"><float_array id="tri-pos-a" count="9">0 0 0 0.1 0 0 0 0.1 0</float_array>
        <technique_common><accessor source="#tri-pos-a" count="3" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
        </accessor></technique_common></source>
      <vertices id="tri-v"><input semantic="POSITION" source="#tri-pos"/></vertices>
      <triangles count="1"><input semantic="VERTEX" source="#tri-v" offset="0"/>
        <p>0 1 2</p></triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n">
    <instance_geometry url="#tri"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""


OBJ = "mtllib part.mtl ../../outside/evil.mtl\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nusemtl m\nf 1 2 3\n"
MTL = "newmtl m\nKd 1 0 0\nmap_Kd -s 1 1 1 tex.png\nmap_Ks ../../outside/secret.png\n"


def _link(name: str, mesh: str | None) -> str:
    visual = f'<visual><geometry><mesh filename="{mesh}"/></geometry></visual>' if mesh else ""
    return (
        f'<link name="{name}"><inertial><mass value="1"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial>'
        f"{visual}</link>"
    )


def urdf(meshes: dict[str, str]) -> str:
    """A cart (actuated slide) with a pendulum, and one fixed link per mesh."""
    links = [_link("cart", None), _link("pole", None)]
    joints = [
        '<joint name="slide" type="prismatic"><parent link="world"/><child link="cart"/>'
        '<axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="5"/></joint>',
        '<joint name="hinge" type="continuous"><parent link="cart"/><child link="pole"/>'
        '<axis xyz="0 1 0"/></joint>',
    ]
    for name, mesh in meshes.items():
        links.append(_link(name, mesh))
        joints.append(
            f'<joint name="fix_{name}" type="fixed"><parent link="pole"/>'
            f'<child link="{name}"/><origin xyz="0 0 0.5"/></joint>'
        )
    return '<robot name="boxed"><link name="world"/>' + "".join(links + joints) + "</robot>"


@pytest.fixture
def tree(tmp_path: Path) -> dict[str, Path]:
    """``robot/`` (the URDF's folder) and ``outside/`` (secrets) side by side."""
    robot, outside = tmp_path / "robot", tmp_path / "outside"
    meshes = robot / "meshes"
    meshes.mkdir(parents=True)
    outside.mkdir()
    (outside / "id_rsa").write_bytes(SECRET)
    (outside / "secret.png").write_bytes(png(b"OUTSIDE-IMAGE"))
    (outside / "outside.stl").write_bytes(stl())
    (outside / "evil.mtl").write_text("newmtl e\nmap_Kd /etc/passwd\n", encoding="ascii")
    (meshes / "tex.png").write_bytes(png(b"INSIDE-IMAGE"))
    (meshes / "fake.png").write_bytes(b"not an image, though named like one\n")
    (meshes / "part.stl").write_bytes(stl())
    (meshes / "link_out.png").symlink_to(outside / "secret.png")
    (meshes / "link_in.png").symlink_to("tex.png")
    (meshes / "link_out.stl").symlink_to(outside / "outside.stl")
    (meshes / "link_in.stl").symlink_to("part.stl")
    (meshes / "part.obj").write_text(OBJ, encoding="ascii")
    (meshes / "part.mtl").write_text(MTL, encoding="ascii")
    images = [
        "tex.png",
        "fake.png",
        "../../outside/secret.png",
        str(outside / "id_rsa"),
        (outside / "secret.png").as_uri(),
        "link_out.png",
        "link_in.png",
        "http://example.com/x.png",
    ]
    extra = (  # every element whose tag holds "init_from" here is read by Pinocchio's loader
        f"<foo><init_from>{outside / 'id_rsa'}</init_from></foo>"
        f'<image id="two"><init_from>tex.png</init_from><init_from>{outside / "secret.png"}'
        f"</init_from></image><my_init_from_x>{outside / 'id_rsa'}</my_init_from_x>"
        f'<image id="v15"><init_from><ref>{outside / "secret.png"}</ref></init_from></image>'
    )
    (meshes / "textured.dae").write_text(collada(images, extra), encoding="utf-8")
    return {"robot": robot, "outside": outside, "meshes": meshes}


def _load(path: Path, **kw: object) -> tuple[pp.Robot, list[warnings.WarningMessage]]:
    robot = pp.Robot.from_urdf(path, actuated=["slide"], **kw)  # type: ignore[arg-type]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot.visual_model  # noqa: B018 - loads the visuals
    return robot, list(caught)


def _refused(caught: list[warnings.WarningMessage]) -> dict[str, MeshRefusedWarning]:
    out = {}
    for w in caught:
        if isinstance(w.message, MeshRefusedWarning):
            out[w.message.file] = w.message
    return out


def _kinds(robot: pp.Robot) -> dict[str, str]:
    """Link name -> "mesh" or "primitive", for the fixed links of :func:`urdf`."""
    out = {}
    for g in robot.visual_model.geometryObjects:
        name = g.name.rsplit("_", 1)[0]
        prim = isinstance(g.geometry, (coal.Box, coal.Sphere))
        out[name] = "primitive" if prim else "mesh"
    return out


# ---------------------------------------------------------------------------- meshes
def test_meshes_outside_the_folder_are_refused_and_drawn_as_primitives(tree):
    outside = tree["outside"]
    meshes = {
        "inside": "meshes/part.stl",
        "link_in": "meshes/link_in.stl",
        "absolute": str(outside / "outside.stl"),
        "file_url": (outside / "outside.stl").as_uri(),
        "dotdot": "../outside/outside.stl",
        "package_dotdot": "package://../outside/outside.stl",
        "link_out": "meshes/link_out.stl",
        "web": "https://example.com/mesh.stl",
    }
    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf(meshes), encoding="utf-8")
    robot, caught = _load(path)
    refused = _refused(caught)
    bad = ["absolute", "file_url", "dotdot", "package_dotdot", "link_out", "web"]
    assert set(refused) == {meshes[k] for k in bad}, [str(w.message) for w in caught]
    for key in bad:
        warning = refused[meshes[key]]
        assert warning.kind == "mesh" and f"link {key!r}" in warning.owner
        assert "drawn as a primitive" in str(warning)
        assert isinstance(warning, MeshNotFoundWarning)  # filters of missing meshes apply
    assert "outside the allowed folders" in refused[meshes["link_out"]].reason
    assert "'https' is not read" in refused[meshes["web"]].reason
    kinds = _kinds(robot)
    assert kinds["inside"] == kinds["link_in"] == "mesh", kinds
    assert all(kinds[k] == "primitive" for k in bad), kinds
    # what Pinocchio reads is a copy in the robot's private folder
    folder = Path(robot._mesh_folder.name).resolve()  # type: ignore[union-attr]
    for g in robot.visual_model.geometryObjects:
        if g.meshPath and not isinstance(g.geometry, (coal.Box, coal.Sphere)):
            assert Path(g.meshPath).resolve().is_relative_to(folder), g.meshPath


def test_a_fifo_or_a_huge_sparse_mesh_is_refused_before_reading(tree):
    meshes_dir = tree["meshes"]
    os.mkfifo(meshes_dir / "pipe.stl")  # opening it would wait for a writer forever
    huge = meshes_dir / "huge.stl"
    with open(huge, "wb") as f:
        f.truncate(2**30)  # 1 GiB, sparse: no disk used
    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf({"pipe": "meshes/pipe.stl", "huge": "meshes/huge.stl"}), "utf-8")
    robot, caught = _load(path)
    refused = _refused(caught)
    assert "not a regular file" in refused["meshes/pipe.stl"].reason
    assert re.search(r"1073741824 bytes, more than max_mesh_bytes = 67108864",
                     refused["meshes/huge.stl"].reason)  # fmt: skip
    assert set(_kinds(robot).values()) == {"primitive"}


def test_max_mesh_bytes_is_a_keyword(tree):
    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf({"part": "meshes/part.stl"}), "utf-8")
    size = (tree["meshes"] / "part.stl").stat().st_size
    robot, caught = _load(path, max_mesh_bytes=size)
    assert _kinds(robot) == {"part": "mesh"} and not _refused(caught)
    robot, caught = _load(path, max_mesh_bytes=size - 1)
    assert _kinds(robot) == {"part": "primitive"}
    assert f"{size} bytes, more than max_mesh_bytes = {size - 1}" in str(
        _refused(caught)["meshes/part.stl"]
    )
    for bad in (0, -5, 1.5, True, "64M"):
        with pytest.raises(ConfigurationError, match="max_mesh_bytes"):
            pp.Robot.from_urdf(path, actuated=["slide"], max_mesh_bytes=bad)  # type: ignore[arg-type]


def test_a_urdf_string_reads_meshes_from_package_dirs_only_not_the_cwd(tree, monkeypatch):
    xml = urdf({"part": "meshes/part.stl"})
    monkeypatch.chdir(tree["robot"])
    robot = pp.Robot.from_urdf(xml, actuated=["slide"])
    with pytest.warns(MeshNotFoundWarning, match="not found"):
        assert _kinds(robot) == {"part": "primitive"}
    robot = pp.Robot.from_urdf(xml, actuated=["slide"], package_dirs=[tree["robot"]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _kinds(robot) == {"part": "mesh"}


def test_package_dirs_are_roots_and_package_urls_stay_inside_them(tree):
    pkg = tree["robot"].parent / "ws"
    (pkg / "pkg_description" / "meshes").mkdir(parents=True)
    (pkg / "pkg_description" / "meshes" / "a.stl").write_bytes(stl())
    xml = urdf(
        {
            "a": "package://pkg_description/meshes/a.stl",
            "up": "package://pkg_description/../../outside/outside.stl",
        }
    )
    robot = pp.Robot.from_urdf(xml, actuated=["slide"], package_dirs=[pkg])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        kinds = _kinds(robot)
    assert kinds == {"a": "mesh", "up": "primitive"}
    assert set(_refused(caught)) == {"package://pkg_description/../../outside/outside.stl"}


# ---------------------------------------------------------------------------- textures
def _blobs(html: str) -> bytes:
    """Every MeshCat command of a page, decoded (the msgpack bytes)."""
    found = re.findall(r'pidpbcCommand\("([A-Za-z0-9+/=]*)"\)', html)
    assert found
    return b"".join(base64.b64decode(b) for b in found)


def test_collada_textures_outside_or_not_images_never_reach_the_page(tree, tmp_path):
    pytest.importorskip("meshcat")
    from pidpbc_pin.viz import meshcat as viz_meshcat

    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf({"textured": "meshes/textured.dae"}), "utf-8")
    robot, caught = _load(path)
    refused = _refused(caught)
    outside = tree["outside"]
    assert set(refused) == {
        "fake.png",
        "../../outside/secret.png",
        str(outside / "id_rsa"),
        (outside / "secret.png").as_uri(),
        str(outside / "secret.png"),
        "link_out.png",
        "http://example.com/x.png",
    }, [str(w.message) for w in caught]
    assert all(w.kind == "texture" and "left out" in str(w) for w in refused.values())
    assert "not a PNG, JPEG, GIF or BMP image" in refused["fake.png"].reason
    assert _kinds(robot) == {"textured": "mesh"}  # the mesh is kept, without those images

    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshRefusedWarning)  # warned once, at loading
        warnings.simplefilter("ignore", DeprecationWarning)
        html = viz_meshcat.static_html(robot)
    blobs = _blobs(html)
    inside = base64.b64encode((tree["meshes"] / "tex.png").read_bytes())
    assert inside in blobs  # tex.png and link_in.png: the allowed image is embedded
    for secret in (SECRET, (outside / "secret.png").read_bytes()):
        assert base64.b64encode(secret) not in blobs
        assert secret not in blobs
    assert b"OUTSIDE-IMAGE" not in blobs and b"id_rsa" not in blobs
    assert viz_meshcat.external_urls(html) == []


def test_obj_materials_and_their_maps_are_sandboxed(tree):
    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf({"part": "meshes/part.obj"}), "utf-8")
    robot, caught = _load(path)
    refused = _refused(caught)
    assert set(refused) == {"../../outside/evil.mtl", "../../outside/secret.png"}
    assert refused["../../outside/evil.mtl"].kind == "material"
    assert refused["../../outside/secret.png"].kind == "texture"
    (geom,) = robot.visual_model.geometryObjects
    copy = Path(geom.meshPath)
    text = copy.read_text(encoding="latin-1")
    (mtllib,) = [ln for ln in text.splitlines() if ln.startswith("mtllib")]
    (material,) = mtllib.split()[1:]
    mtl = (copy.parent / material).read_text(encoding="latin-1")
    assert "secret" not in mtl and "map_Ks" not in mtl
    (kd,) = [ln for ln in mtl.splitlines() if ln.startswith("map_Kd")]
    assert kd.startswith("map_Kd -s 1 1 1 texture")
    image = copy.parent / kd.split()[-1]
    assert image.read_bytes() == (tree["meshes"] / "tex.png").read_bytes()
    assert sorted(p.name for p in copy.parent.iterdir()) == sorted(
        [copy.name, material, image.name]
    )


def test_the_copies_go_with_the_robot(tree):
    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf({"part": "meshes/part.stl"}), "utf-8")
    robot, _ = _load(path)
    folder = Path(robot._mesh_folder.name)  # type: ignore[union-attr]
    assert folder.is_dir() and oct(folder.stat().st_mode & 0o777) == "0o700"
    del robot
    import gc

    gc.collect()
    assert not folder.exists()


def test_the_cli_shows_the_refusals(tree, tmp_path):
    path = tree["robot"] / "robot.urdf"
    outside = tree["outside"]
    path.write_text(
        urdf({"textured": "meshes/textured.dae", "abs": str(outside / "outside.stl")}), "utf-8"
    )
    out = tmp_path / "o"
    proc = subprocess.run(
        [sys.executable, "-m", "pidpbc_pin.cli", "simulate", str(path), "--actuated", "slide",
         "--gains", pp.SEC_6_2.cli_gains(), "--q-star", "0", "0", "--t-final", "0.1",
         "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "MeshRefusedWarning" in proc.stderr
    assert str(outside / "id_rsa") in proc.stderr and str(outside / "outside.stl") in proc.stderr
    html = next(out.glob("*.html")).read_text(encoding="utf-8")
    assert base64.b64encode(SECRET) not in _blobs(html)


def test_image_magic_bytes():
    assert next(s for m, s in _meshes.IMAGE_MAGIC.items() if png(b"x").startswith(m)) == ".png"
    assert _meshes.MAX_MESH_BYTES == 64 * 2**20


def test_urdf_material_textures_are_sandboxed(tree):
    outside = tree["outside"]
    xml = urdf({"inside": "meshes/part.stl", "out": "meshes/part.stl"})
    xml = xml.replace(
        '<link name="inside">',
        '<material name="outer"><texture filename="../outside/secret.png"/></material>'
        '<link name="inside">',
    ).replace(
        '<mesh filename="meshes/part.stl"/></geometry></visual></link><link name="out">',
        '<mesh filename="meshes/part.stl"/></geometry><material name="inner">'
        '<texture filename="meshes/tex.png"/></material></visual></link><link name="out">',
    )
    assert xml.count("<texture") == 2
    path = tree["robot"] / "robot.urdf"
    path.write_text(xml, encoding="utf-8")
    robot, caught = _load(path)
    refused = _refused(caught)
    assert set(refused) == {"../outside/secret.png"}, [str(w.message) for w in caught]
    assert refused["../outside/secret.png"].owner == "material 'outer'"
    folder = Path(robot._mesh_folder.name).resolve()  # type: ignore[union-attr]
    textures = [g.meshTexturePath for g in robot.visual_model.geometryObjects]
    for texture in filter(None, textures):
        assert Path(texture).resolve().is_relative_to(folder), texture
    copies = [p.read_bytes() for p in folder.rglob("texture*")]
    assert copies == [(tree["meshes"] / "tex.png").read_bytes()]
    assert (outside / "secret.png").read_bytes() not in copies


def test_a_geometry_model_given_by_the_caller_is_sandboxed_too(tree):
    pytest.importorskip("meshcat")
    import pinocchio as pin

    from pidpbc_pin.viz import meshcat as viz_meshcat

    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf({"textured": "meshes/textured.dae"}), "utf-8")
    loaded = pp.Robot.from_urdf(path, actuated=["slide"])
    gmodel = pin.buildGeomFromUrdf(
        loaded.model, str(path), pin.GeometryType.VISUAL, package_dirs=[str(tree["robot"])]
    )
    (original,) = [g.meshPath for g in gmodel.geometryObjects]
    robot = pp.Robot.from_model(loaded.model, ["slide"], visual_model=gmodel)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        html = viz_meshcat.static_html(robot)
    refused = _refused(caught)
    assert "../../outside/secret.png" in refused and "link_out.png" in refused
    assert "tex.png" not in refused and "link_in.png" not in refused
    assert gmodel.geometryObjects[0].meshPath == original  # the caller's model is unchanged
    blobs = _blobs(html)
    assert base64.b64encode((tree["meshes"] / "tex.png").read_bytes()) in blobs
    assert base64.b64encode(SECRET) not in blobs
    assert base64.b64encode((tree["outside"] / "secret.png").read_bytes()) not in blobs


def test_every_reading_of_a_name_is_checked(tree):
    """A ``file://`` URL read raw (``%20`` kept) or decoded, a name with blanks around it:
    whichever reading finds a file outside, the mesh is refused."""
    outside = tree["outside"]
    (outside / "a%20b.stl").write_bytes(stl())  # found only by the raw reading
    (outside / "c d.stl").write_bytes(stl())  # found only by the decoded one
    meshes = {
        "raw": "file://" + str(outside / "a%20b.stl"),
        "decoded": (outside / "c d.stl").as_uri(),
        "blank": "  " + str(outside / "outside.stl") + " ",
    }
    path = tree["robot"] / "robot.urdf"
    path.write_text(urdf(meshes), encoding="utf-8")
    robot, caught = _load(path)
    assert set(_refused(caught)) == set(meshes.values()), [str(w.message) for w in caught]
    assert set(_kinds(robot).values()) == {"primitive"}


def test_confine_draws_any_mesh_not_copied_as_a_primitive(tmp_path):
    copies = tmp_path / "copies"
    (copies / "m").mkdir(parents=True)
    xml = urdf({"a": str(tmp_path / "elsewhere.stl"), "b": "copies/m/mesh.stl"})
    with pytest.warns(MeshNotFoundWarning, match=r"2 visual mesh\(es\) not found") as caught:
        out = _meshes.confine(xml, str(copies), "test")
    message = str(caught[0].message)
    assert len(caught) == 1 and "<mesh" not in out and out.count("<box") == 2
    assert "elsewhere.stl" in message and "copies/m/mesh.stl" in message
    inside = urdf({"a": str(copies / "m" / "mesh.stl")})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _meshes.confine(inside, str(copies), "test") == inside
    with pytest.warns(MeshNotFoundWarning, match=r"1 visual mesh\(es\) could not be loaded"):
        assert "<mesh" not in _meshes.confine(inside, str(copies), "test", replace_all=True)
