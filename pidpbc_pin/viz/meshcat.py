"""3-D playback of a robot or a closed-loop trajectory with MeshCat.

Two ways to watch a :class:`~pidpbc_pin.simulation.Trajectory`:

- :func:`play` drives a live MeshCat viewer (Pinocchio's
  ``pinocchio.visualize.MeshcatVisualizer`` with the robot's URDF visual geometry) at the
  simulation's real-time rate, e.g. inside a Jupyter notebook;
- :func:`save_html` (or :func:`static_html` for the string) writes a single, self-contained
  HTML file: MeshCat's viewer JavaScript, the robot's meshes and a ``meshcat.animation``
  clip are inlined, nothing is fetched from the network, and any browser plays it offline.

:func:`save_html` starts no server: the MeshCat commands that Pinocchio's visualiser sends are
collected in memory by a window object that keeps the scene tree the way the MeshCat server
does, then written out as HTML. :func:`play` needs a server (it starts one unless given a
viewer) because a browser has to be connected to it.

Pages are bounded whatever the run's length: at most :data:`MAX_FRAMES` keyframes
(``max_frames=``); a longer run plays faster than ``rate`` asks, so that the whole motion
fits, which the page states (its title bar and a line in its corner) and a
:class:`~pidpbc_pin.errors.FrameBudgetWarning` reports. Each keyframe costs about
:data:`BYTES_PER_KEY` bytes per visual geometry, so the page stays under about
``viewer (0.9 MB) + meshes + MAX_FRAMES * geometries * BYTES_PER_KEY`` (5 MB for the
cart-pendulum at the default budget). The page is written in slices of
:data:`WRITE_CHUNK` characters, so Ctrl-C interrupts a write within a slice and leaves no
partial file.

The paper's example systems move in the x-z plane; the default camera looks along the +y axis
(x to the right, z up) and is placed to frame the bounding box of the bodies over the whole
motion (:func:`fit_camera`).

meshcat is an optional dependency, imported only when one of these functions runs; its absence
raises :class:`MeshcatUnavailable` (a :class:`~pidpbc_pin.errors.PidPbcError` and an
``ImportError``) saying what to install.
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import math
import os
import re
import sys
import time
import types
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeAlias, TypedDict, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._files import atomic_write, check_output_path
from .._lazy import lazy_type
from .._urdf import caller_stacklevel
from ..errors import (
    ConfigurationError,
    FrameBudgetWarning,
    MeshcatUnavailable,
    NotSelfContained,
    PidPbcError,
)
from ..protocols import FloatArray, TrajectoryLike
from ..robot import Robot, require_robot
from ..validation import integer, number, vector

# meshcat, its viewer and IPython are imported by the first function that needs them
if TYPE_CHECKING:
    from IPython.display import HTML
    from meshcat.animation import Animation
    from meshcat.visualizer import Visualizer
    from pinocchio.visualize import MeshcatVisualizer
else:
    HTML = lazy_type("IPython.display", "HTML")
    Animation = lazy_type("meshcat.animation", "Animation")
    Visualizer = lazy_type("meshcat.visualizer", "Visualizer")
    MeshcatVisualizer = lazy_type("pinocchio.visualize", "MeshcatVisualizer")

__all__ = [
    "CameraView",
    "MeshcatUnavailable",
    "NotSelfContained",
    "embed",
    "external_urls",
    "fit_camera",
    "play",
    "save_html",
    "static_html",
]

#: Node under which the robot's geometry is placed in the viewer.
ROOT_NODE = "pinocchio"

#: Most keyframes a page holds (two minutes at 30 fps); a longer motion plays faster.
MAX_FRAMES = 3600

#: Measured size of one keyframe of one visual geometry in the page [bytes] (position and
#: quaternion tracks, msgpack then base64): the page grows by about this much per frame
#: and geometry.
BYTES_PER_KEY = 200

#: Characters written at a time by :func:`save_html` (Ctrl-C is seen between slices).
WRITE_CHUNK = 1 << 20


@contextlib.contextmanager
def _quiet_imports() -> Iterator[None]:
    """Hide the DeprecationWarning that ``import meshcat`` raises (zmq.eventloop)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        yield


def _meshcat() -> types.ModuleType:
    """The ``meshcat`` module, with ``meshcat.animation`` and Pinocchio's visualiser loaded."""
    try:
        with _quiet_imports():
            import meshcat
            import meshcat.animation  # noqa: F401
            import pinocchio.visualize  # noqa: F401
    except ImportError as exc:
        raise MeshcatUnavailable(exc) from exc
    return meshcat


# --------------------------------------------------------------------------- in-memory window
@dataclass
class _Node:
    """A node of the scene tree: the last message of each kind that concerns it."""

    children: dict[str, _Node] = field(default_factory=dict)
    object: bytes | None = None
    properties: list[bytes] = field(default_factory=list)
    transform: bytes | None = None
    animation: bytes | None = None

    def find(self, path: Sequence[str]) -> _Node:
        node = self
        for name in path:
            node = node.children.setdefault(name, _Node())
        return node

    def walk(self) -> Iterator[_Node]:
        yield self
        for child in self.children.values():
            yield from child.walk()


class _Command(Protocol):
    """A MeshCat command (``meshcat.commands.SetObject``...)."""

    def lower(self) -> dict[str, Any]:  # the message, a msgpack-able dict of any values
        ...


class _RecordingWindow:
    """Stands in for ``meshcat.visualizer.ViewerWindow`` without a server.

    Keeps the scene the way MeshCat's server does (last transform and object per node,
    properties in order, ``delete`` removes a subtree) and turns it into the viewer commands
    of a static page.
    """

    def __init__(self) -> None:
        self.tree = _Node()

    def send(self, command: _Command) -> None:
        import umsgpack

        data = command.lower()
        cmd = data["type"]
        path = [p for p in data["path"].split("/") if p]
        blob = umsgpack.packb(data)
        if cmd in ("set_transform", "set_animation"):  # the last one counts
            setattr(self.tree.find(path), cmd[len("set_") :], blob)
        elif cmd == "set_object":
            node = self.tree.find(path)
            node.object, node.properties = blob, []
        elif cmd == "set_property":
            self.tree.find(path).properties.append(blob)
        elif cmd == "delete" and path:
            self.tree.find(path[:-1]).children.pop(path[-1], None)
        elif cmd == "delete":
            self.tree = _Node()
        else:
            raise PidPbcError(f"MeshCat command {cmd!r} needs a live viewer (use play())")

    def commands(self) -> list[bytes]:
        """Scene commands in tree order, animations last (they refer to the nodes)."""
        nodes = list(self.tree.walk())  # each: its object, its properties in order, its transform
        scene = [c for n in nodes for c in (n.object, *n.properties, n.transform) if c is not None]
        return scene + [n.animation for n in nodes if n.animation is not None]

    def get_scene(self) -> str:  # what meshcat.Visualizer.static_html() asks its window for
        return "".join(_page(self.commands()))


def _viewer_js() -> str:
    package_file = _meshcat().__file__
    assert package_file is not None  # a regular package, not a namespace one
    js = Path(package_file).with_name("viewer").joinpath("dist", "main.min.js").read_text("utf-8")
    # An inline <script> ends at the first "</script"; MeshCat's bundle has none, but guard.
    return js.replace("</script", "<\\/script")


_DECODE_JS = """
function pidpbcCommand(b64) {
  var s = atob(b64), a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}
"""


def _page(
    commands: Sequence[bytes], after: str = "", title: str = "MeshCat", note: str = ""
) -> list[str]:
    """A self-contained HTML page that replays ``commands`` in order, then runs ``after``,
    as its parts: ``"".join`` of them is the page; the odd-numbered parts are the base64
    commands (nothing in them is fetched), the even ones the rest (checked for URLs)."""
    parts = [
        f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{escape(title, quote=False)}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#pidpbc-note {{ position: fixed; left: 8px; bottom: 8px; font: 12px sans-serif;
  color: #333; background: rgba(255, 255, 255, 0.7); padding: 2px 6px; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{f'<div id="pidpbc-note">{escape(note, quote=False)}</div>' if note else ""}
<script>
{_viewer_js()}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{_DECODE_JS}
"""
    ]
    for c in commands:
        parts[-1] += 'pidpbcCommand("'
        parts += [base64.b64encode(c).decode("ascii"), '");\n']
    parts[-1] += f"""{after}
</script>
</body>
</html>
"""
    return parts


# --------------------------------------------------------------------------- URL check
_QUOTE = r"""["']?\s*"""
_EXTERNAL = r"""((?:[a-zA-Z][a-zA-Z0-9+.-]*:)?//[^"'\s)>]*)"""
_URL_PATTERNS = [
    re.compile(prefix + _QUOTE + _EXTERNAL)
    for prefix in (
        r"""\b(?:src|href|action|poster|srcset|background)\s*=\s*""",  # HTML attributes
        r"""url\(\s*""",  # CSS
        r"""@import\s+(?:url\()?\s*""",
        r"""\b(?:fetch|import|importScripts)\s*\(\s*""",  # JavaScript
        r"""\bfrom\s+(?=["'])""",
        r"""\bnew\s+(?:WebSocket|EventSource|(?:Shared)?Worker)\(\s*""",
        r"""\.open\(\s*["'][A-Z]+["']\s*,\s*""",  # XMLHttpRequest
    )
]


def external_urls(html: str) -> list[str]:
    """References in ``html`` that a browser would fetch from outside the page.

    Looks for absolute or protocol-relative URLs (``https://``, ``//host``, ``ws://``...) in
    ``src=``/``href=``-like attributes, CSS ``url(...)`` and ``@import``, and JavaScript
    ``fetch(...)``, ``import``, ``XMLHttpRequest.open``, ``WebSocket``/``Worker``
    constructors. ``data:`` and ``blob:`` URIs, and strings that are never fetched (such as
    the XHTML namespace ``http://www.w3.org/1999/xhtml`` in ``createElementNS``), are not
    reported.

    Returns:
        The URLs found, in order of appearance (duplicates removed).
    """
    if not isinstance(html, str):
        raise ConfigurationError(f"html must be a str, got {type(html).__name__} {html!r:.60}")
    found = [(m.start(1), m.group(1)) for pattern in _URL_PATTERNS for m in pattern.finditer(html)]
    return list(dict.fromkeys(url for _, url in sorted(found)))  # in order, duplicates removed


# --------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class CameraView:
    """A camera placement in world coordinates [m].

    Attributes:
        target: point looked at (the orbit centre of MeshCat's mouse controls).
        position: camera position.
        fov_deg: vertical field of view [deg]; ``None`` keeps MeshCat's (75 deg). A narrow
            one seen from farther away flattens the perspective, closer to the paper's
            side views.
    """

    target: tuple[float, float, float]
    position: tuple[float, float, float]
    fov_deg: float | None = None

    def __post_init__(self) -> None:
        target = tuple(float(x) for x in vector("camera target", self.target, 3))
        position = tuple(float(x) for x in vector("camera position", self.position, 3))
        if np.allclose(target, position):
            raise ConfigurationError("the camera position coincides with its target")
        if self.fov_deg is not None:
            fov = number("fov_deg", self.fov_deg, low=0.0, high=180.0, open_low=True)
            if fov >= 180.0:
                raise ConfigurationError(f"fov_deg must be in (0, 180), got {self.fov_deg}")
            object.__setattr__(self, "fov_deg", fov)
        object.__setattr__(self, "target", target)
        object.__setattr__(self, "position", position)

    def apply(self, vis: Visualizer) -> None:
        """Point MeshCat's default camera of ``vis`` (a ``meshcat.Visualizer``) this way.

        MeshCat's mouse controls orbit about, and its camera looks at, the world origin,
        whatever the transform of ``/Cameras/default``. So the scene is moved instead: the
        nodes ``/meshcat`` (everything a ``meshcat.Visualizer`` draws), ``/Grid`` and
        ``/Axes`` are translated by ``-target``, and the camera is placed at
        ``position - target``. Its node ``/Cameras/default/rotated`` is rotated by +90 deg
        about x (three.js is y-up), so a world offset (dx, dy, dz) is set as (dx, dz, -dy).
        """
        target = np.asarray(self.target)
        offset = np.asarray(self.position) - target
        for node in ("/meshcat", "/Grid", "/Axes"):
            vis[node].set_transform(pin.SE3(np.eye(3), -target).homogeneous)
        vis["/Cameras/default"].set_transform(np.eye(4))
        camera = vis["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
        if self.fov_deg is not None:
            camera.set_property("fov", self.fov_deg)


class _CameraPlacement(TypedDict):
    target: tuple[float, float, float]
    position: tuple[float, float, float]


class CameraDict(_CameraPlacement, total=False):
    """A camera as a dict: ``target`` and ``position`` [m], optionally ``fov_deg`` [deg]
    (the fields of :class:`CameraView`)."""

    fov_deg: float | None


#: What the ``camera`` argument accepts: ``"auto"`` (or ``None``: :func:`fit_camera`),
#: ``"default"`` (or ``False``: MeshCat's own), a :class:`CameraView`, or a dict with
#: ``target``, ``position`` [m] and optionally ``fov_deg`` [deg].
CameraSpec: TypeAlias = "CameraView | CameraDict | str | bool | None"


def _local_box(geometry_object: pin.GeometryObject) -> FloatArray | None:
    """The 8 corners (8, 3) [m] of a geometry's bounding box in its own frame, scaled."""
    geom = geometry_object.geometry
    try:
        geom.computeLocalAABB()
        box = geom.aabb_local
        lo, hi = np.asarray(box.min_, dtype=float), np.asarray(box.max_, dtype=float)
    except (AttributeError, RuntimeError):
        return None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None  # unbounded shapes (planes, half-spaces)
    scale = np.asarray(geometry_object.meshScale, dtype=float).reshape(-1)
    return np.array(list(itertools.product(*zip(lo * scale, hi * scale, strict=True))))


def _motion_boxes(
    robot: Robot, qs: FloatArray, max_frames: int = 200
) -> tuple[tuple[FloatArray, FloatArray] | None, tuple[FloatArray, FloatArray] | None]:
    """World bounding boxes (lo, hi) [m] of the moving and of the static visuals over qs."""
    model, gmodel = robot.model, robot.visual_model
    data, gdata = model.createData(), pin.GeometryData(gmodel)
    step = max(1, int(math.ceil(len(qs) / max_frames)))
    sample = list(qs[::step]) + [qs[-1]]
    objects = enumerate(gmodel.geometryObjects)  # (index, object, corners) of the bounded ones
    boxes = [(k, g, box) for k, g in objects if (box := _local_box(g)) is not None]
    moving: list[FloatArray] = []
    static: list[FloatArray] = []
    for q in sample:
        pin.updateGeometryPlacements(model, data, gmodel, gdata, robot.configuration(q))
        for k, g, corners in boxes:
            M = gdata.oMg[k]
            world = corners @ np.asarray(M.rotation).T + np.asarray(M.translation)
            (moving if g.parentJoint != 0 else static).append(world)

    def bounds(points: list[FloatArray]) -> tuple[FloatArray, FloatArray] | None:  # (K, 8, 3)
        return (np.min(points, axis=(0, 1)), np.max(points, axis=(0, 1))) if points else None

    return bounds(moving), bounds(static)


def _view_axis(robot: Robot, qs: FloatArray, lo: FloatArray, hi: FloatArray) -> str:
    """The horizontal world axis, x or y, to look along so that the motion is seen flat.

    At the first configuration, each joint's unit world rotation axis (a revolute joint) or
    sliding direction (a prismatic one) adds its |x| and |y| components to, respectively
    subtracts them from, the scores of x and y; when that does not decide, the axis along
    which the bodies' bounding box is thinnest wins.
    """
    J = pin.computeJointJacobians(robot.model, robot.model.createData(), robot.configuration(qs[0]))
    score = np.zeros(2)  # x, y
    for w, v in zip(J[3:].T, J[:3].T, strict=True):
        if np.linalg.norm(w) > 1e-9:
            score += np.abs(w[:2]) / np.linalg.norm(w)
        elif np.linalg.norm(v) > 1e-9:
            score -= np.abs(v[:2]) / np.linalg.norm(v)
    if abs(score[0] - score[1]) > 1e-6:
        return "x" if score[0] > score[1] else "y"
    return "x" if (hi[0] - lo[0]) < (hi[1] - lo[1]) else "y"


def fit_camera(
    robot: Robot,
    qs: ArrayLike,
    *,
    axis: str = "auto",
    aspect: float = 4.0 / 3.0,
    fov_deg: float = 30.0,
    margin: float = 1.15,
    min_half_size: float = 0.05,
) -> CameraView:
    """A side camera, z up, looking horizontally at the motion and framing it.

    The paper's systems move in the x-z plane and are seen from the -y side looking along +y
    (x to the right). A robot that moves in the y-z plane (revolute joints about x) is seen
    from the +x side looking along -x (y to the right). ``axis="auto"`` picks between the
    two from the joint axes at the first configuration.

    The box framed is the union over ``qs`` of the world bounding boxes of the robot's moving
    visual geometry, joined with its static geometry (parts fixed to the world) unless that
    would more than double the box's diagonal (a long rail or incline is then cropped).

    Args:
        robot: a :class:`~pidpbc_pin.robot.Robot`.
        qs: configurations (N, n) or (n,) in the paper's coordinates (q_u, q_a).
        axis: ``"y"`` (look along +y), ``"x"`` (look along -x) or ``"auto"``.
        aspect: width / height of the view [-]; 4/3 for an 800 x 600 page.
        fov_deg: vertical field of view of the camera [deg].
        margin: factor > 1 of free space around the box [-].
        min_half_size: smallest half-extent framed [m].

    Returns:
        The :class:`CameraView`.
    """
    require_robot(robot)
    if not isinstance(axis, str) or axis not in ("auto", "x", "y"):
        raise ConfigurationError(f"axis must be 'auto', 'x' or 'y', got {axis!r}")
    aspect = number("aspect", aspect, low=0.0, open_low=True)
    fov_deg = number("fov_deg", fov_deg, low=0.0, high=179.0, open_low=True)
    margin = number("margin", margin, low=1.0)
    min_half_size = number("min_half_size", min_half_size, low=0.0, open_low=True)
    try:
        nd = np.ndim(qs)
    except ValueError:  # ragged nested lists
        nd = 2
    qs = np.atleast_2d(vector("qs", qs, robot.n, ndim=nd if nd in (1, 2) else 2))
    moving, static = _motion_boxes(robot, qs)
    lo, hi = moving or static or (np.full(3, -min_half_size), np.full(3, min_half_size))
    if moving is not None and static is not None:
        ulo, uhi = np.minimum(lo, static[0]), np.maximum(hi, static[1])
        if np.linalg.norm(uhi - ulo) <= 2.0 * np.linalg.norm(hi - lo):
            lo, hi = ulo, uhi
    if axis == "auto":
        axis = _view_axis(robot, qs, lo, hi)
    centre = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), min_half_size)
    across, depth = (half[0], half[1]) if axis == "y" else (half[1], half[0])
    tan = math.tan(math.radians(fov_deg) / 2.0)
    reach = margin * max(half[2], across / aspect) / tan
    distance = reach + depth  # from the box centre, so that the near face is at `reach`
    offset = np.array([0.0, -distance, 0.0]) if axis == "y" else np.array([distance, 0.0, 0.0])
    return CameraView(tuple(centre), tuple(centre + offset), fov_deg)


# --------------------------------------------------------------------------- frames
def _robot_of(
    traj_or_robot: TrajectoryLike | Robot, robot: Robot | None = None
) -> tuple[Robot, TrajectoryLike | None]:
    """(robot, trajectory or None) from a Trajectory or a Robot."""
    if hasattr(traj_or_robot, "model") and hasattr(traj_or_robot, "configuration"):
        return cast("Robot", traj_or_robot), None
    if robot is None:
        robot = getattr(getattr(traj_or_robot, "controller", None), "robot", None)
    if robot is None:
        raise ConfigurationError(
            f"cannot tell which robot moves in this {type(traj_or_robot).__name__}: it has no "
            ".controller.robot (e.g. after Trajectory.load_npz); pass robot=..."
        )
    return robot, traj_or_robot


def _samples(
    robot: Robot,
    traj: TrajectoryLike | None,
    q: ArrayLike | None,
    t: ArrayLike | None,
    fps: float,
    rate: float,
    max_frames: int | None = None,
) -> tuple[FloatArray, FloatArray, float]:
    """Frame times on the simulation clock [s], configurations (K, n) and playback rate:
    ``fps`` frames per second of playback, one per ``rate / fps`` seconds of simulated time;
    at most ``max_frames`` frames, the rate raised so that the whole motion fits."""
    fps = number("fps", fps, low=0.0, open_low=True)
    rate = number("rate", rate, low=0.0, open_low=True)
    if traj is not None:
        q, t = traj.q, traj.t
    qs = np.zeros((1, robot.n)) if q is None else np.atleast_2d(np.asarray(q, dtype=float))
    times = np.arange(len(qs)) / fps * rate if t is None else np.asarray(t, dtype=float).reshape(-1)
    if qs.ndim != 2 or qs.shape[1] != robot.n or not len(qs):
        raise ConfigurationError(
            f"configurations have shape {qs.shape}; expected (N, {robot.n}) with N >= 1"
        )
    if times.shape != (len(qs),):
        raise ConfigurationError(f"{times.size} times for {len(qs)} configurations")
    if np.any(np.diff(times) < 0):
        raise ConfigurationError("times must be non-decreasing")
    # a set-point change holds two samples at one instant; q is continuous there
    keep = np.append(np.diff(times) > 0, True)
    times, qs = times[keep], qs[keep]
    span = float(times[-1] - times[0])
    if max_frames is not None and span * fps / rate + 1e-9 >= max_frames:
        rate = span * fps / (max_frames - 1)  # the motion in (max_frames - 1) / fps s of playback
    count = int(math.floor(span * fps / rate + 1e-9)) + 1
    frame_t = times[0] + np.arange(count) * rate / fps
    frame_q = np.stack([np.interp(frame_t, times, qs[:, i]) for i in range(robot.n)], axis=1)
    return frame_t, frame_q, rate


def _load(
    robot: Robot, vis: Visualizer, camera: CameraView | None, grid: bool
) -> MeshcatVisualizer:
    """A Pinocchio MeshcatVisualizer of ``robot`` drawing into the meshcat Visualizer ``vis``."""
    _meshcat()
    viz = pin.visualize.MeshcatVisualizer(robot.model, None, robot.visual_model)
    with _quiet_imports():
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName=ROOT_NODE)
    _scene_options(vis, camera, grid)
    return viz


def _scene_options(vis: Visualizer, camera: CameraView | None, grid: bool) -> None:
    if camera is not None:
        camera.apply(vis)
    vis["/Grid"].set_property("visible", bool(grid))


def _camera(robot: Robot, qs: FloatArray, camera: CameraSpec) -> CameraView | None:
    if camera is None or camera == "auto":
        return fit_camera(robot, qs)
    if camera is False or camera == "default":
        return None
    if isinstance(camera, CameraView):
        return camera
    if isinstance(camera, dict):
        return CameraView(camera["target"], camera["position"], camera.get("fov_deg"))
    raise ConfigurationError(
        f"camera must be 'auto', 'default', a CameraView or a dict(target=, position=); "
        f"got {camera!r}"
    )


# --------------------------------------------------------------------------- static HTML
def static_html(
    traj_or_robot: TrajectoryLike | Robot,
    q: ArrayLike | None = None,
    *,
    t: ArrayLike | None = None,
    fps: float = 30.0,
    rate: float = 1.0,
    camera: CameraSpec = "auto",
    play: bool = True,
    loop: bool = True,
    start_time: float | None = None,
    grid: bool = False,
    title: str | None = None,
    robot: Robot | None = None,
    max_frames: int = MAX_FRAMES,
) -> str:
    """The self-contained HTML page of :func:`save_html`, as a string."""
    meshcat = _meshcat()
    robot, traj = _robot_of(traj_or_robot, robot)
    frame_t, frame_q, rate, note = _frame_budget(robot, traj, q, t, fps, rate, max_frames)
    view = _camera(robot, frame_q, camera)
    window = _RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    viz = _load(robot, vis, view, grid)
    viz.display(robot.configuration(frame_q[0]))

    after = ""
    if len(frame_q) > 1:
        anim = _animation(meshcat, robot, viz, vis, frame_q, fps)
        vis.set_animation(anim, play=bool(play), repetitions=math.inf if loop else 1)
        if start_time is not None:
            start = number("start_time", start_time)
            # seconds of playback: simulated time from the first frame, divided by rate
            seek = min(max((start - frame_t[0]) / rate, 0.0), (len(frame_q) - 1) / fps)
            after = _seek_js(seek, bool(play))
    name = title or getattr(traj, "robot_name", None) or robot.name
    label = f"{name} - pidpbc_pin" + (f" (played at {rate:.4g}x real time)" if note else "")
    if note:
        after += f"\n// pidpbc_pin: {note}"
    parts = _page(window.commands(), after=after, title=label, note=note)
    if urls := external_urls("".join(parts[0::2])):  # the parts that are not base64 commands
        raise NotSelfContained(urls)
    return "".join(parts)


def _frame_budget(
    robot: Robot,
    traj: TrajectoryLike | None,
    q: ArrayLike | None,
    t: ArrayLike | None,
    fps: float,
    rate: float,
    max_frames: int,
) -> tuple[FloatArray, FloatArray, float, str]:
    """(frame times, frame configurations, playback rate, note): at most ``max_frames``
    frames, the rate raised when the motion at ``rate`` would need more."""
    if integer("max_frames", max_frames) < 2:
        raise ConfigurationError(f"max_frames must be an int >= 2, got {max_frames!r}")
    frame_t, frame_q, fast = _samples(robot, traj, q, t, fps, rate, max_frames)
    if fast == rate:
        return frame_t, frame_q, rate, ""
    span = float(frame_t[-1] - frame_t[0])
    note = (
        f"played at {fast:.4g}x real time (asked: {rate:.4g}x): {span:.6g} s of simulated "
        f"time in {len(frame_q)} frames, the frame budget (max_frames = {max_frames})"
    )
    warnings.warn(FrameBudgetWarning(note), stacklevel=caller_stacklevel())
    return frame_t, frame_q, fast, note


def _seek_js(seconds: float, keep_playing: bool) -> str:
    """Move MeshCat's animator to ``seconds`` of its clip (and pause there unless playing)."""
    resume = "" if keep_playing else "a.pause();"
    seconds = float(seconds)
    return (
        "(function () { var a = viewer.animator; if (!a.actions.length) return;"
        f" a.play(); {resume} a.seek({seconds!r}); a.display_progress({seconds!r}); }})();"
    )


def _animation(
    meshcat: types.ModuleType,
    robot: Robot,
    viz: MeshcatVisualizer,
    vis: Visualizer,
    frame_q: FloatArray,
    fps: float,
) -> Animation:
    """A ``meshcat.animation.Animation`` with one keyframe per row of frame_q.

    Keys are rigid placements (position, quaternion) of each visual; mesh scales stay those
    of the static scene, since an animation track of MeshCat carries no scale.
    """
    anim = meshcat.animation.Animation(default_framerate=fps)
    gmodel, gdata = viz.visual_model, viz.visual_data
    names = [viz.getViewerNodeName(g, pin.GeometryType.VISUAL) for g in gmodel.geometryObjects]
    for k, q in enumerate(frame_q):
        pin.updateGeometryPlacements(viz.model, viz.data, gmodel, gdata, robot.configuration(q))
        with anim.at_frame(vis, k) as frame:
            for gid, name in enumerate(names):
                frame[name].set_transform(gdata.oMg[gid].homogeneous)
    return anim


def save_html(
    traj_or_robot: TrajectoryLike | Robot,
    path: str | os.PathLike[str],
    q: ArrayLike | None = None,
    *,
    t: ArrayLike | None = None,
    fps: float = 30.0,
    rate: float = 1.0,
    camera: CameraSpec = "auto",
    play: bool = True,
    loop: bool = True,
    start_time: float | None = None,
    grid: bool = False,
    title: str | None = None,
    robot: Robot | None = None,
    max_frames: int = MAX_FRAMES,
) -> str:
    """Write a self-contained HTML animation of a trajectory (or a robot pose) to ``path``.

    The page holds MeshCat's viewer, the robot's visual geometry and a keyframe animation
    (``meshcat.animation.Animation``, ``fps`` keyframes per second of playback, linearly
    interpolated from the trajectory); it fetches nothing from the network (checked: a page
    that would raises :class:`NotSelfContained`). No MeshCat server is started.

    Args:
        traj_or_robot: a :class:`~pidpbc_pin.simulation.Trajectory`, or a
            :class:`~pidpbc_pin.robot.Robot` together with ``q``.
        path: HTML file to write (parent folders are created; written to a temporary name
            beside it and renamed when complete, so never left truncated).
        q: with a Robot: one configuration (n,) or a sequence (N, n), in (q_u, q_a) order
            [rad] / [m]; the zero configuration if omitted.
        t: with a Robot and a sequence q: its times (N,) [s]; default ``rate / fps`` apart.
        fps: keyframes per second of playback [1/s].
        rate: playback speed [-]: 1 is real time, 0.5 half speed.
        camera: ``"auto"`` (:func:`fit_camera`: a side view across the plane of motion,
            along +y for the paper's x-z systems, framing the whole motion), ``"default"``
            (MeshCat's own, looking along -x at the origin), a :class:`CameraView` or
            ``dict(target=..., position=..., fov_deg=...)`` [m], [deg].
        play: start playing when the page opens.
        loop: repeat forever (else play once).
        start_time: simulated time [s] at which the animation opens (paused there if
            ``play`` is False): handy for a still of a given instant.
        grid: show MeshCat's ground grid (seen edge-on from the side camera, it is off by
            default).
        title: page title; defaults to the robot name.
        robot: the Robot of a trajectory that has no ``controller`` (loaded from a file).
        max_frames: most keyframes in the page (default :data:`MAX_FRAMES`); a motion that
            would need more at ``rate`` plays faster, so that it fits, and the page says
            so (with a :class:`~pidpbc_pin.errors.FrameBudgetWarning`). The page's size is
            then bounded whatever the run's length (see the module's description).

    Returns:
        The path written, as a string.

    Raises:
        KeyboardInterrupt: Ctrl-C while the page is made or written (seen within a
            :data:`WRITE_CHUNK` slice); no file is left at ``path`` (the old one stays).
    """
    path = check_output_path(path, "path", create_parents=True)  # checked before the work
    page = static_html(
        traj_or_robot,
        q,
        t=t,
        fps=fps,
        rate=rate,
        camera=camera,
        play=play,
        loop=loop,
        start_time=start_time,
        grid=grid,
        title=title,
        robot=robot,
        max_frames=max_frames,
    )
    with atomic_write(path, "w", argument="path", create_parents=True) as f:
        for i in range(0, len(page), WRITE_CHUNK):
            f.write(page[i : i + WRITE_CHUNK])
    return path


def embed(
    traj_or_robot: TrajectoryLike | Robot,
    q: ArrayLike | None = None,
    *,
    height: int = 420,
    **kwargs: Any,
) -> HTML:
    """The page of :func:`static_html` in an ``<iframe srcdoc>``, for a notebook cell.

    Unlike :func:`play` it needs no server, so it also shows in a notebook executed
    headless and then opened in Jupyter. The page (about 2 MB with MeshCat's viewer) is
    stored in the notebook.

    Args:
        traj_or_robot, q: as in :func:`save_html`.
        height: height of the frame [px].
        **kwargs: passed to :func:`static_html` (``fps``, ``camera``, ``start_time``...).

    Returns:
        An ``IPython.display.HTML`` object.
    """
    from IPython.display import HTML

    page = static_html(traj_or_robot, q, **kwargs)
    srcdoc = page.replace("&", "&amp;").replace('"', "&quot;")
    return HTML(
        f'<div style="height: {int(height)}px; width: 100%; overflow: hidden; resize: both">'
        f'<iframe srcdoc="{srcdoc}" style="width: 100%; height: 100%; border: none">'
        "</iframe></div>"
    )


# --------------------------------------------------------------------------- live playback
def _in_notebook() -> bool:
    ipython = sys.modules.get("IPython")
    return ipython is not None and hasattr(ipython.get_ipython(), "kernel")


def play(
    traj_or_robot: TrajectoryLike | Robot,
    q: ArrayLike | None = None,
    *,
    t: ArrayLike | None = None,
    viewer: Visualizer | MeshcatVisualizer | None = None,
    rate: float = 1.0,
    fps: float = 30.0,
    camera: CameraSpec = "auto",
    show: bool | None = None,
    wait: bool = False,
    repeat: int = 1,
    grid: bool = False,
    robot: Robot | None = None,
) -> MeshcatVisualizer:
    """Play a trajectory (or show a robot pose) live in a MeshCat viewer.

    Frames are time-stamped on the simulation clock and shown at wall-clock time
    ``(t_k - t_0) / rate``: the call sleeps between frames and skips none, so a slow
    connection only delays. In a Jupyter notebook a new viewer is displayed in the cell
    output first.

    Args:
        traj_or_robot: a :class:`~pidpbc_pin.simulation.Trajectory`, or a Robot with ``q``.
        q: with a Robot: one configuration (n,) or a sequence (N, n) [rad] / [m].
        t: with a Robot and a sequence q: its times (N,) [s].
        viewer: a ``meshcat.Visualizer`` or a Pinocchio ``MeshcatVisualizer`` returned by an
            earlier call, to reuse; by default a new one (with its own server) is started.
        rate: playback speed [-]: 1 is real time.
        fps: frames per second of playback [1/s].
        camera: as in :func:`save_html`.
        show: display the viewer in the notebook cell (default: when running in a notebook
            and the viewer is new).
        wait: block until a browser is connected to the viewer before playing.
        repeat: number of times to play the motion.
        grid: show MeshCat's ground grid.
        robot: the Robot of a trajectory that has no ``controller``.

    Returns:
        The Pinocchio ``MeshcatVisualizer``; pass it back as ``viewer=`` to reuse the window,
        ``.viewer.url()`` gives its address.
    """
    meshcat = _meshcat()
    robot, traj = _robot_of(traj_or_robot, robot)
    frame_t, frame_q, _ = _samples(robot, traj, q, t, fps, rate)
    view = _camera(robot, frame_q, camera)
    created = viewer is None
    if viewer is None:
        with _quiet_imports():
            viewer = meshcat.Visualizer()
    if hasattr(viewer, "viewer") and hasattr(viewer, "display"):  # a MeshcatVisualizer
        viz = viewer
        _scene_options(viz.viewer, view, grid)
    else:
        viz = _load(robot, viewer, view, grid)
    if show or (show is None and created and _in_notebook()):
        from IPython.display import display

        display(viz.viewer.jupyter_cell())
    if wait:
        viz.viewer.wait()
    for _ in range(max(int(repeat), 1)):
        start = time.perf_counter()
        for tk, qk in zip(frame_t, frame_q, strict=False):
            time.sleep(max(start + (tk - frame_t[0]) / rate - time.perf_counter(), 0.0))
            viz.display(robot.configuration(qk))
    return viz
