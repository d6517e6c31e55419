"""Figures (pidpbc_pin.viz.plots) and MeshCat playback / static HTML (pidpbc_pin.viz.meshcat).

Plots are checked on what they draw: one axes per coordinate, the line data equal to the
trajectory's, units in the labels, the Lyapunov check flagging a rise (and only a real one).
The HTML animation is decoded back into MeshCat commands and compared with Pinocchio's
forward kinematics; its self-containment is checked on every URL the page holds.
"""

from __future__ import annotations

import base64
import math
import re
import struct
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import PidPbcError
from pidpbc_pin.viz import meshcat as vm
from pidpbc_pin.viz import plots

#: Data drawn must be the trajectory's to this tolerance (only float conversions happen).
DATA_TOL = 1e-12
#: Keyframe placements must match forward kinematics to this tolerance [m] / [-].
POSE_TOL = 1e-9


# --------------------------------------------------------------------------- fixtures
@dataclass
class FakeController:
    robot: Any


@dataclass
class FakeTrajectory:
    """The fields of pidpbc_pin.simulate.Trajectory that the viz code reads."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    z1: np.ndarray
    z2: Any
    y_d: np.ndarray
    det_K: np.ndarray
    K: np.ndarray
    H_d: np.ndarray
    U: np.ndarray
    q_star: np.ndarray
    status: str
    message: str
    coordinate_names: tuple[str, ...]
    robot_name: str
    controller: Any


def make_trajectory(
    robot: pp.Robot,
    *,
    t_final: float = 6.0,
    samples: int = 301,
    amplitude: float = 0.5,
    switch: float = 3.0,
    lyapunov_bump: float = 0.0,
    status: str = "success",
) -> FakeTrajectory:
    """Damped oscillations of every coordinate, a set-point change of q_a at ``switch`` [s]
    (with the duplicated sample that simulate() writes there), and H_d = U decreasing except
    for an optional smooth rise of height ``lyapunov_bump`` [J] around t = 1 s."""
    t = np.linspace(0.0, t_final, samples)
    k = int(np.searchsorted(t, switch))
    if k < t.size:
        t = np.insert(t, k, t[k])  # left and right limits at the switch
    n, m, s = robot.n, robot.m, robot.s
    w = 1.5 + np.arange(n)
    phase = 0.3 * np.arange(n)
    decay = np.exp(-0.5 * t)[:, None]
    arg = w * t[:, None] + phase
    q = amplitude * decay * np.cos(arg)
    v = amplitude * decay * (-0.5 * np.cos(arg) - w * np.sin(arg))
    q_star = np.zeros((t.size, n))
    q_star[k + 1 :, s:] = -0.3
    u = np.exp(-t)[:, None] * np.sin(2.0 * t[:, None] + np.arange(m))
    gains = 2.0 + np.cos(q[:, :1]) + 0.1 * np.arange(m)  # (N, m)
    K = np.einsum("ni,ij->nij", gains, np.eye(m))
    H = 5.0 * np.exp(-t) + (np.arange(t.size) > k) * 1.0
    H = H + lyapunov_bump / (1.0 + np.exp(-10.0 * (t - 1.0)))
    return FakeTrajectory(
        t=t,
        q=q,
        v=v,
        tau=u + 0.25,
        u=u,
        z1=np.zeros((t.size, m)),
        z2=None,
        y_d=np.zeros((t.size, m)),
        det_K=np.linalg.det(K),
        K=K,
        H_d=H,
        U=H + 1e-13,
        q_star=q_star,
        status=status,
        message="",
        coordinate_names=robot.coordinate_names,
        robot_name=robot.name,
        controller=FakeController(robot),
    )


@pytest.fixture(scope="module")
def double_pendulum() -> pp.Robot:
    return pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])


@pytest.fixture(scope="module")
def traj(incline: pp.Robot) -> FakeTrajectory:
    return make_trajectory(incline)


def data_lines(ax: Any, gid: str) -> list[Any]:
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


def png_size(path: str) -> tuple[int, int]:
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


# --------------------------------------------------------------------------- plots
def test_positions_one_axes_per_coordinate_with_data_and_set_point(traj, incline):
    from matplotlib.figure import Figure

    fig = plots.plot_positions(traj)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == incline.n
    units = {"revolute": "[rad]", "prismatic": "[m]"}
    for i, ax in enumerate(fig.axes):
        (line,) = data_lines(ax, f"q[{i}]")
        np.testing.assert_allclose(line.get_xdata(), traj.t, atol=DATA_TOL)
        np.testing.assert_allclose(line.get_ydata(), traj.q[:, i], atol=DATA_TOL)
        (star,) = data_lines(ax, f"q_star[{i}]")
        assert star.get_linestyle() == "--", "set point must be dashed"
        np.testing.assert_allclose(star.get_ydata(), traj.q_star[:, i], atol=DATA_TOL)
        label = ax.get_ylabel()
        assert incline.coordinate_names[i] in label
        assert units[incline.joint_kinds[i]] in label
    assert fig.axes[-1].get_xlabel() == "t [s]"
    assert "q_{u}" in fig.axes[0].get_ylabel() and "q_{a}" in fig.axes[1].get_ylabel()


def test_positions_in_degrees_scale_only_angles(traj, incline):
    fig = plots.plot_positions(traj, angles="deg")
    for i, ax in enumerate(fig.axes):
        angular = incline.joint_kinds[i] in ("revolute", "continuous")
        scale = 180.0 / math.pi if angular else 1.0
        (line,) = data_lines(ax, f"q[{i}]")
        np.testing.assert_allclose(line.get_ydata(), traj.q[:, i] * scale, atol=DATA_TOL)
        assert ("[deg]" if angular else "[m]") in ax.get_ylabel()
    with pytest.raises(pp.ConfigurationError, match="'rad' or 'deg'"):
        plots.plot_positions(traj, angles="grad")


def test_velocities_data_and_units(traj, incline):
    fig = plots.plot_velocities(traj)
    assert len(fig.axes) == incline.n
    for i, ax in enumerate(fig.axes):
        (line,) = data_lines(ax, f"v[{i}]")
        np.testing.assert_allclose(line.get_ydata(), traj.v[:, i], atol=DATA_TOL)
        unit = "[rad/s]" if incline.joint_kinds[i] == "revolute" else "[m/s]"
        assert unit in ax.get_ylabel()


def test_input_shows_u_and_scalar_gain(traj, incline):
    fig = plots.plot_input(traj, show_tau=True)
    assert len(fig.axes) == incline.m + 1
    (u_line,) = data_lines(fig.axes[0], "u[0]")
    np.testing.assert_allclose(u_line.get_ydata(), traj.u[:, 0], atol=DATA_TOL)
    (tau_line,) = data_lines(fig.axes[0], "tau[0]")
    np.testing.assert_allclose(tau_line.get_ydata(), traj.tau[:, 0], atol=DATA_TOL)
    assert "[N]" in fig.axes[0].get_ylabel(), "the cart is prismatic: force in N"
    (k_line,) = data_lines(fig.axes[-1], "K")
    np.testing.assert_allclose(k_line.get_ydata(), traj.K[:, 0, 0], atol=DATA_TOL)
    assert fig.axes[-1].get_ylabel() == "$K(q_u)$"


def test_input_with_two_actuators_shows_det_k(crane):
    traj = make_trajectory(crane)
    fig = plots.plot_input(traj)
    assert len(fig.axes) == crane.m + 1 == 3
    for j in range(crane.m):
        (line,) = data_lines(fig.axes[j], f"u[{j}]")
        np.testing.assert_allclose(line.get_ydata(), traj.u[:, j], atol=DATA_TOL)
    (det_line,) = data_lines(fig.axes[-1], "K")
    np.testing.assert_allclose(det_line.get_ydata(), traj.det_K, atol=DATA_TOL)
    assert "det" in fig.axes[-1].get_ylabel()


def test_trajectory_figure_holds_every_panel(traj, incline):
    fig = plots.plot_trajectory(traj)
    n, m = incline.n, incline.m
    assert len(fig.axes) == n + n + (m + 1) + 1
    gids = {ln.get_gid() for ax in fig.axes for ln in ax.get_lines()}
    for i in range(n):
        assert {f"q[{i}]", f"v[{i}]", f"q_star[{i}]"} <= gids
    assert {"u[0]", "K", "H_d", "U"} <= gids
    assert fig.get_suptitle() == incline.name
    no_lyap = plots.plot_trajectory(traj, lyapunov=False)
    assert len(no_lyap.axes) == n + n + (m + 1)


def test_sweep_overlays_one_line_per_trajectory(incline):
    trajs = [make_trajectory(incline, amplitude=a) for a in (0.2, 0.5, 0.8)]
    labels = ["k_a = 10", "k_a = 50", "k_a = 100"]
    fig = plots.plot_sweep(trajs, labels, quantity="positions")
    assert len(fig.axes) == incline.n
    for i, ax in enumerate(fig.axes):
        lines = data_lines(ax, f"q[{i}]")
        assert [ln.get_label() for ln in lines] == labels
        for ln, tr in zip(lines, trajs, strict=False):
            np.testing.assert_allclose(ln.get_ydata(), tr.q[:, i], atol=DATA_TOL)
        assert len({ln.get_color() for ln in lines}) == 3, "each trajectory its own colour"
        assert len(data_lines(ax, f"q_star[{i}]")) == 1, "a shared set point is drawn once"
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == labels

    full = plots.plot_sweep(trajs, labels)
    assert len(full.axes) == incline.n * 2 + incline.m + 1
    (legend,) = full.legends
    assert [t.get_text() for t in legend.get_texts()] == labels

    # with a title the legend moves below the plots: the two must not overlap
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    titled = plots.plot_sweep(trajs, labels, title="k_a sweep")
    FigureCanvasAgg(titled).draw()
    renderer = titled.canvas.get_renderer()
    (legend,) = titled.legends
    box_legend = legend.get_window_extent(renderer)
    box_title = titled._suptitle.get_window_extent(renderer)
    assert not box_legend.overlaps(box_title)
    assert box_legend.y1 <= min(ax.get_window_extent(renderer).y0 for ax in titled.axes) + 1


def test_sweep_marks_failed_runs_and_rejects_bad_arguments(incline, crane):
    ok = make_trajectory(incline)
    bad = make_trajectory(incline, status="singular_gain")
    fig = plots.plot_sweep([ok, bad], ["a", "b"], quantity="input")
    labels = [ln.get_label() for ln in data_lines(fig.axes[0], "u[0]")]
    assert labels == ["a", "b (singular_gain)"]
    with pytest.raises(pp.ConfigurationError, match="2 labels for 3 trajectories"):
        plots.plot_sweep([ok, ok, ok], ["a", "b"])
    with pytest.raises(pp.ConfigurationError, match="quantity"):
        plots.plot_sweep([ok], ["a"], quantity="torques")
    with pytest.raises(pp.ConfigurationError, match=r"\(s, m\)"):
        plots.plot_sweep([ok, make_trajectory(crane)])
    with pytest.raises(pp.ConfigurationError, match="no trajectory"):
        plots.plot_sweep([])


def _check_text(fig: Any) -> Any:
    (text,) = [t for t in fig.axes[0].texts if t.get_gid() == "lyapunov-check"]
    return text


def test_lyapunov_plot_of_decreasing_h_d_reports_no_rise(traj):
    fig = plots.plot_lyapunov(traj)
    ax = fig.axes[0]
    (h_line,) = data_lines(ax, "H_d")
    np.testing.assert_allclose(h_line.get_ydata(), traj.H_d, atol=DATA_TOL)
    (u_line,) = data_lines(ax, "U")
    np.testing.assert_allclose(u_line.get_ydata(), traj.U, atol=DATA_TOL)
    assert not data_lines(ax, "H_d:increase"), "the jump at the set-point switch is not a rise"
    text = _check_text(fig)
    assert "INCREASES" not in text.get_text() and "non-increasing" in text.get_text()
    switches = [ln for ln in ax.get_lines() if ln.get_gid() == "switch"]
    assert len(switches) == 1 and switches[0].get_xdata()[0] == pytest.approx(3.0)


def test_lyapunov_plot_flags_an_increasing_h_d(incline):
    traj = make_trajectory(incline, lyapunov_bump=2.0)
    fig = plots.plot_lyapunov(traj)
    (marks,) = data_lines(fig.axes[0], "H_d:increase")
    rising = np.flatnonzero(np.diff(traj.H_d) > 0)
    rising = rising[traj.t[rising + 1] < 2.5]  # the bump, not the switch at t = 3 s
    np.testing.assert_allclose(marks.get_xdata(), traj.t[rising + 1], atol=DATA_TOL)
    assert np.all(np.abs(marks.get_xdata() - 1.0) < 0.6), "the rise is around t = 1 s"
    text = _check_text(fig)
    assert "INCREASES" in text.get_text() and text.get_color() == "red"


def test_lyapunov_check_flips_at_its_tolerance(incline):
    """A single rise of 0.9 tolerance passes, one of 1.1 tolerance is flagged."""
    rtol, atol, k = 1e-6, 1e-9, 40
    verdicts = []
    for factor in (0.9, 1.1):
        tr = make_trajectory(incline, switch=math.inf)
        H = np.linspace(5.0, 1.0, tr.t.size)
        tol = atol + rtol * np.max(np.abs(H))
        H[k + 1] = H[k] + factor * tol  # later samples are all below H[k]
        tr.H_d, tr.U = H, H.copy()
        fig = plots.plot_lyapunov(tr, rtol=rtol, atol=atol)
        verdicts.append(bool(data_lines(fig.axes[0], "H_d:increase")))
    assert verdicts == [False, True]


def test_plots_leave_pyplot_alone(traj):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plots.plot_trajectory(traj)
    plots.plot_sweep([traj, traj], ["a", "b"])
    assert plt.get_fignums() == before, "figures must not be registered with pyplot"


def test_units_without_controller_come_from_robot_argument(traj, incline):
    loaded = make_trajectory(incline)
    loaded.controller = None
    bare = plots.plot_positions(loaded)
    assert "[rad]" not in bare.axes[0].get_ylabel(), "no robot: no unit can be claimed"
    fig = plots.plot_positions(loaded, robot=incline)
    assert "[rad]" in fig.axes[0].get_ylabel() and "[m]" in fig.axes[1].get_ylabel()


def test_save_figure_writes_png_of_the_requested_size(traj, tmp_path):
    fig = plots.plot_positions(traj)
    width, height = fig.get_size_inches()
    path = plots.save_figure(fig, tmp_path / "sub" / "q.png", dpi=100)
    assert path.endswith("q.png")
    assert png_size(path) == (round(width * 100), round(height * 100))
    with open(path, "rb") as f:
        assert len(f.read()) > 5000, "a figure with axes and text is not a near-empty PNG"
    pdf = plots.save_figure(plots.plot_input(traj), tmp_path / "u.pdf")
    with open(pdf, "rb") as f:
        assert f.read(5) == b"%PDF-"


def test_plots_work_on_a_real_simulation(incline):
    gains = pp.SEC_6_2.gains
    ctrl = pp.PIDPBC(incline, gains, np.zeros(2), cancel_potential=False)
    traj = pp.simulate(
        ctrl, np.array([np.deg2rad(20.0), -0.6]), t_final=1.0, setpoints=[(0.5, [0.0, -0.3])]
    )
    fig = plots.plot_trajectory(traj, angles="deg")
    (line,) = data_lines(fig.axes[0], "q[0]")
    np.testing.assert_allclose(line.get_ydata(), np.rad2deg(traj.q[:, 0]), atol=DATA_TOL)
    lyap = plots.plot_lyapunov(traj, rtol=1e-6)
    assert "INCREASES" not in _check_text(lyap).get_text(), _check_text(lyap).get_text()


# --------------------------------------------------------------------------- static HTML
_COMMAND = re.compile(r'pidpbcCommand\("([A-Za-z0-9+/=]*)"\)')


def decode_commands(html: str) -> list[dict]:
    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(b)) for b in _COMMAND.findall(html)]


def by_type(commands: list[dict], kind: str) -> list[dict]:
    return [c for c in commands if c["type"] == kind]


def visual_paths(robot: pp.Robot) -> list[str]:
    return [f"/meshcat/pinocchio/visuals/{g.name}" for g in robot.visual_model.geometryObjects]


def placements(robot: pp.Robot, q: np.ndarray) -> list[pin.SE3]:
    data = robot.model.createData()
    gdata = pin.GeometryData(robot.visual_model)
    pin.forwardKinematics(robot.model, data, robot.configuration(q))
    pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
    return [gdata.oMg[k].copy() for k in range(robot.visual_model.ngeoms)]


def test_static_html_is_self_contained(traj, tmp_path):
    path = vm.save_html(traj, tmp_path / "anim" / "incline.html")
    with open(path, encoding="utf-8") as f:
        html = f.read()
    fetchable = re.compile(
        r"""(?:\b(?:src|href)\s*=\s*["']?|url\(\s*["']?|fetch\(\s*["'])\s*(?:https?:)?//""",
        re.IGNORECASE,
    )
    assert not fetchable.findall(html), "a src/href/url()/fetch() points outside the file"
    assert vm.external_urls(html) == []
    # Every http(s) string left is an XML namespace (createElementNS), never fetched.
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", html))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls
    assert "<script src" not in html and "<link" not in html


def test_external_url_detector():
    found = vm.external_urls(
        '<script src="https://cdn.example.org/three.js"></script>'
        "<style>@import url(//fonts.example.org/a.css); b { background: url('http://x.org/i.png') }"
        "</style><script>fetch('https://api.example.org/q'); new WebSocket(\"ws://h:1/\");"
        "import m from 'https://esm.example.org/m.js';</script>"
    )
    assert found == [
        "https://cdn.example.org/three.js",
        "//fonts.example.org/a.css",
        "http://x.org/i.png",
        "https://api.example.org/q",
        "ws://h:1/",
        "https://esm.example.org/m.js",
    ]
    local = (
        '<img src="data:image/png;base64,AAAA"><a href="#top">x</a>'
        '<script>document.createElementNS("http://www.w3.org/1999/xhtml", "a");'
        "fetch('data:application/octet-binary;base64,AAAA'); var s = a.href = b;</script>"
    )
    assert vm.external_urls(local) == []


def test_static_html_refuses_a_page_that_fetches(traj, monkeypatch):
    monkeypatch.setattr(vm, "_viewer_js", lambda: "fetch('https://example.org/x.bin');")
    with pytest.raises(vm.NotSelfContained, match="https://example.org/x.bin") as err:
        vm.static_html(traj)
    assert isinstance(err.value, PidPbcError) and err.value.urls == ("https://example.org/x.bin",)


def test_static_html_holds_geometry_and_animation_matching_kinematics(traj, incline):
    fps = 20.0
    html = vm.static_html(traj, fps=fps)
    commands = decode_commands(html)
    objects = {c["path"] for c in by_type(commands, "set_object")}
    for path in visual_paths(incline):
        assert path in objects, f"geometry {path} missing from the page"
    (anim,) = by_type(commands, "set_animation")
    assert commands[-1] is anim, "the animation comes after the nodes it moves"
    assert anim["options"] == {"play": True, "repetitions": math.inf}
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == set(visual_paths(incline))

    t_unique = np.unique(traj.t)
    frames = int(math.floor((t_unique[-1] - t_unique[0]) * fps + 1e-9)) + 1
    for k in (0, 7, frames - 1):
        t_k = traj.t[0] + k / fps
        q_k = np.array([np.interp(t_k, traj.t, traj.q[:, i]) for i in range(incline.n)])
        for path, M in zip(visual_paths(incline), placements(incline, q_k), strict=False):
            clip = clips[path]
            assert clip["fps"] == fps
            tracks = {tr["name"]: tr for tr in clip["tracks"]}
            pos, quat = tracks[".position"]["keys"], tracks[".quaternion"]["keys"]
            assert len(pos) == len(quat) == frames
            assert pos[k]["time"] == k
            np.testing.assert_allclose(pos[k]["value"], M.translation, atol=POSE_TOL)
            xyzw = pin.Quaternion(M.rotation).coeffs()  # (x, y, z, w)
            sign = np.sign(np.dot(quat[k]["value"], xyzw)) or 1.0
            np.testing.assert_allclose(np.multiply(quat[k]["value"], sign), xyzw, atol=POSE_TOL)


def test_paused_page_seeks_to_the_requested_time(traj):
    html = vm.static_html(traj, play=False, loop=False, start_time=2.0, rate=0.5)
    (anim,) = by_type(decode_commands(html), "set_animation")
    assert anim["options"] == {"play": False, "repetitions": 1}
    # 2 s of simulated time at half speed is 4 s into the clip.
    assert "a.pause(); a.seek(4.0);" in html
    clamped = vm.static_html(traj, play=False, start_time=1e6)
    duration = (math.floor(traj.t[-1] * 30 + 1e-9)) / 30
    assert f"a.seek({duration!r})" in clamped


def test_static_pose_of_a_robot(double_pendulum):
    q = np.array([0.4, -0.7])
    html = vm.static_html(double_pendulum, q)
    commands = decode_commands(html)
    assert not by_type(commands, "set_animation")
    transforms = {c["path"]: c["matrix"] for c in by_type(commands, "set_transform")}
    for g, path, M in zip(
        double_pendulum.visual_model.geometryObjects,
        visual_paths(double_pendulum),
        placements(double_pendulum, q),
        strict=False,
    ):
        matrix = np.array(transforms[path]).reshape(4, 4).T  # column-major on the wire
        expected = M.homogeneous.copy()
        expected[:3, :3] = expected[:3, :3] * np.asarray(g.meshScale)
        np.testing.assert_allclose(matrix, expected, atol=1e-6)


def test_continuous_joints_animate_through_their_configuration(tmp_path):
    robot = pp.load_model("inertia_wheel_pendulum")
    traj = make_trajectory(robot, amplitude=2.5)
    html = vm.static_html(traj, fps=10)
    (anim,) = by_type(decode_commands(html), "set_animation")
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    q_end = traj.q[-1]
    for path, M in zip(visual_paths(robot), placements(robot, q_end), strict=False):
        pos = {tr["name"]: tr for tr in clips[path]["tracks"]}[".position"]["keys"][-1]
        np.testing.assert_allclose(pos["value"], M.translation, atol=1e-6)


def _visual_corners(robot: pp.Robot, qs: np.ndarray) -> np.ndarray:
    pts = []
    for q in qs:
        for g, M in zip(robot.visual_model.geometryObjects, placements(robot, q), strict=False):
            if g.parentJoint == 0:
                continue
            geom = g.geometry
            geom.computeLocalAABB()
            lo, hi = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
            for c in np.array(np.meshgrid(*zip(lo, hi, strict=False))).reshape(3, -1).T:
                pts.append(M.act(c * np.asarray(g.meshScale)))
    return np.array(pts)


@pytest.mark.parametrize(
    "name, look",
    [("cart_pendulum_incline", (0.0, 1.0, 0.0)), ("double_pendulum", (-1.0, 0.0, 0.0))],
)
def test_camera_looks_across_the_motion_plane_and_frames_it(name, look, incline, double_pendulum):
    robot = incline if name == "cart_pendulum_incline" else double_pendulum
    traj = make_trajectory(robot, amplitude=1.0)
    view = vm.fit_camera(robot, traj.q)
    forward = np.subtract(view.target, view.position)
    forward /= np.linalg.norm(forward)
    np.testing.assert_allclose(forward, look, atol=1e-12, err_msg=name)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(forward, up)
    half = math.radians(view.fov_deg) / 2.0
    for p in _visual_corners(robot, traj.q[::10]):
        d = p - np.asarray(view.position)
        depth = d @ forward
        assert depth > 0, f"{name}: a body is behind the camera"
        assert abs(d @ up) / depth <= math.tan(half) * 1.0001, f"{name}: cut at top/bottom"
        assert abs(d @ right) / depth <= math.tan(half) * 4 / 3 * 1.0001, f"{name}: cut at a side"


def test_camera_commands_move_the_scene_to_the_orbit_centre(traj, incline):
    view = vm.CameraView(target=(0.5, 0.0, 0.2), position=(0.5, -2.0, 0.7), fov_deg=25.0)
    commands = decode_commands(vm.static_html(traj, camera=view))
    transforms = {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in by_type(commands, "set_transform")
    }
    for node in ("/meshcat", "/Grid", "/Axes"):
        np.testing.assert_allclose(transforms[node][:3, 3], [-0.5, 0.0, -0.2], err_msg=node)
    props = {(c["path"], c["property"]): c["value"] for c in by_type(commands, "set_property")}
    cam = "/Cameras/default/rotated/<object>"
    # world offset (0, -2, 0.5) in the camera's y-up node: (x, z, -y)
    np.testing.assert_allclose(props[(cam, "position")], [0.0, 0.5, 2.0], atol=1e-12)
    assert props[(cam, "fov")] == 25.0
    assert props[("/Grid", "visible")] is False
    with pytest.raises(pp.ConfigurationError, match="coincides"):
        vm.CameraView((0, 0, 0), (0, 0, 0))
    with pytest.raises(pp.ConfigurationError, match="camera must be"):
        vm.static_html(traj, camera="top")


def test_html_arguments_are_checked(traj, incline):
    with pytest.raises(pp.ConfigurationError, match="fps"):
        vm.static_html(traj, fps=0)
    with pytest.raises(pp.ConfigurationError, match="rate"):
        vm.static_html(traj, rate=-1.0)
    backwards = make_trajectory(incline)
    backwards.t = backwards.t[::-1].copy()
    with pytest.raises(pp.ConfigurationError, match="non-decreasing"):
        vm.static_html(backwards)
    orphan = make_trajectory(incline)
    orphan.controller = None
    with pytest.raises(pp.ConfigurationError, match="robot="):
        vm.static_html(orphan)
    assert by_type(decode_commands(vm.static_html(orphan, robot=incline)), "set_animation")
    empty = make_trajectory(incline)
    empty.t, empty.q = empty.t[:0].copy(), empty.q[:0].copy()
    with pytest.raises(pp.ConfigurationError, match=r"with N >= 1"):
        vm.static_html(empty)  # it was an IndexError
    with pytest.raises(pp.ConfigurationError, match=r"with N >= 1"):
        vm.static_html(incline, np.zeros((0, incline.n)))


# --------------------------------------------------------------------------- MeshCat server
@pytest.fixture
def server_viewer():
    """A meshcat.Visualizer with its own server, killed afterwards."""
    meshcat = vm._meshcat()
    with vm._quiet_imports():
        vis = meshcat.Visualizer()
    try:
        yield vis
    finally:
        window = vis.window
        window.zmq_socket.close(linger=0)
        if window.server_proc is not None:
            window.server_proc.kill()
            window.server_proc.wait(timeout=10)


_SERVER_COMMAND = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)')


def test_in_memory_scene_equals_meshcat_servers(server_viewer, traj, incline):
    """The page's commands are those MeshCat's own server would put in its static_html()."""
    import umsgpack

    meshcat = vm._meshcat()
    frame_t, frame_q, _ = vm._samples(incline, traj, None, None, 15.0, 1.0)
    view = vm.fit_camera(incline, frame_q)
    scenes = []
    for vis in (meshcat.Visualizer(window=vm._RecordingWindow()), server_viewer):
        viz = vm._load(incline, vis, view, False)
        viz.display(incline.configuration(frame_q[0]))
        vis.set_animation(vm._animation(meshcat, incline, viz, vis, frame_q, 15.0), play=True)
        scenes.append(vis.static_html())
    uuid = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")

    def canonical(blob: str) -> str:
        """The command with its three.js UUIDs numbered in order of appearance."""
        text = repr(umsgpack.unpackb(base64.b64decode(blob)))
        names: dict[str, str] = {}
        return uuid.sub(lambda m: names.setdefault(m.group(0), f"uuid{len(names)}"), text)

    ours = sorted(canonical(b) for b in _COMMAND.findall(scenes[0]))
    theirs = sorted(canonical(b) for b in _SERVER_COMMAND.findall(scenes[1]))
    assert len(theirs) > 10
    assert ours == theirs


def test_play_runs_at_the_requested_rate_and_ends_on_the_last_pose(
    server_viewer, traj, incline, monkeypatch
):
    import time
    import types

    import umsgpack

    slept: list[float] = []

    def sleep(seconds: float) -> None:
        slept.append(seconds)
        time.sleep(seconds)

    # play's own clock, its sleeps recorded: how long the frames take to send depends on the
    # machine's load, so the upper bound is asserted on what play asks for, not on the wall
    monkeypatch.setattr(
        vm, "time", types.SimpleNamespace(perf_counter=time.perf_counter, sleep=sleep)
    )
    rate, fps = 12.0, 10.0
    start = time.perf_counter()
    viz = vm.play(traj, viewer=server_viewer, rate=rate, fps=fps, show=False)
    elapsed = time.perf_counter() - start
    duration = (traj.t[-1] - traj.t[0]) / rate
    # no frame before its time (the schedule is a lower bound whatever the load) ...
    assert elapsed >= duration * 0.99, f"played {duration:.2f} s of motion in {elapsed:.2f} s"
    # ... and no waiting beyond it: the sleeps fill at most the schedule
    assert slept and sum(slept) <= duration, (sum(slept), duration)
    assert viz.viewer is server_viewer
    scene = server_viewer.static_html()
    transforms = {}
    for blob in _SERVER_COMMAND.findall(scene):
        cmd = umsgpack.unpackb(base64.b64decode(blob))
        if cmd["type"] == "set_transform":
            transforms[cmd["path"]] = np.array(cmd["matrix"]).reshape(4, 4).T
    frames = int(math.floor((traj.t[-1] - traj.t[0]) * fps / rate + 1e-9))
    t_last = traj.t[0] + frames * rate / fps
    q_last = [np.interp(t_last, traj.t, traj.q[:, i]) for i in range(incline.n)]
    for g, path, M in zip(
        incline.visual_model.geometryObjects,
        visual_paths(incline),
        placements(incline, q_last),
        strict=False,
    ):
        expected = M.homogeneous.copy()
        expected[:3, :3] *= np.asarray(g.meshScale)
        np.testing.assert_allclose(transforms[path], expected, atol=1e-6, err_msg=path)
    # Reusing the visualiser shows a single pose without loading the model again.
    again = vm.play(incline, np.zeros(incline.n), viewer=viz, show=False)
    assert again is viz


# --------------------------------------------------------------------------- optional import
def test_missing_meshcat_says_what_to_install(monkeypatch, traj):
    monkeypatch.setitem(sys.modules, "meshcat", None)
    monkeypatch.setitem(sys.modules, "meshcat.animation", None)
    with pytest.raises(vm.MeshcatUnavailable, match="pip install meshcat") as err:
        vm.save_html(traj, "never-written.html")
    assert isinstance(err.value, ImportError) and isinstance(err.value, PidPbcError)


def test_meshcat_deprecation_warning_does_not_reach_the_user(tmp_path):
    script = textwrap.dedent(
        f"""
        import numpy as np, pidpbc_pin as pp
        from pidpbc_pin.viz import meshcat as vm
        robot = pp.load_model("cart_pole")
        vm.save_html(robot, {str(tmp_path / "pose.html")!r}, q=np.array([0.3, 0.1]))
        """
    )
    out = subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c", script],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "pose.html").stat().st_size > 100_000


def test_embed_wraps_the_page_in_an_iframe(traj):
    pytest.importorskip("IPython")
    html = vm.embed(traj, height=300, fps=10).data
    assert html.startswith('<div style="height: 300px;') and '<iframe srcdoc="' in html
    start = html.index('<iframe srcdoc="') + len('<iframe srcdoc="')
    inner = html[start : html.rindex('" style=')]
    assert '"' not in inner, "quotes in srcdoc must be escaped"
    page = inner.replace("&quot;", '"').replace("&amp;", "&")
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    commands = decode_commands(page)
    assert by_type(commands, "set_animation") and by_type(commands, "set_object")
