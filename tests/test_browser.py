"""The static HTML animation rendered by headless Chromium (software WebGL).

The pages come from :func:`pidpbc_pin.viz.meshcat.save_html` for a closed-loop run of the
paper's cart-pendulum on an incline (Sec. 6.2, the gains of its animation, Fig. 12). Each
page opens paused at a chosen time (``play=False, start_time=t``: the page seeks MeshCat's
animator there), so a screenshot shows the animation at that instant. The robot's pixels are
those that change when its moving bodies are hidden (a copy of the page with one extra
``set_property visible=false`` command per body); they must be many, inside the frame, and
move between two instants. The animation at time t must look like the static pose q(t).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.viz import meshcat as vm

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        CHROMIUM is None,
        reason="headless Chromium not found on PATH (apt-get install chromium)",
    ),
]

#: Software WebGL (SwiftShader); ``--use-gl=swiftshader`` instead renders a blank page.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
)
WIDTH, HEIGHT = 800, 600
#: Virtual time given to the page to load, run its commands and render [ms].
BUDGET_MS = 3000
#: A pixel "differs" when a colour channel changes by more than this [0-255].
PIXEL_DELTA = 24
#: The moving bodies cover at least this many pixels of the 800 x 600 view (measured: about
#: 14 000 with the fitted camera; MeshCat's default camera gives far fewer).
MIN_ROBOT_PIXELS = 8000
#: Two instants of the motion differ in at least this many pixels (measured: about 28 000).
MIN_MOTION_PIXELS = 10000
#: The animation at t and the static pose q(t) may differ in at most this share of the
#: robot's pixels (antialiasing of edges).
MAX_POSE_MISMATCH = 0.02
T_A, T_B = 0.0, 0.6


@pytest.fixture(scope="module")
def traj(robot):
    gains = pp.Gains(ke=5.0, ka=50.0, ku=-450.0, KP=1.0, KI=2.0, KD=0.1)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(2), cancel_potential=False)
    return pp.simulate(
        ctrl, np.array([np.deg2rad(20.0), -0.6]), t_final=2.0, solver=pp.Solver(n_out=201)
    )


@pytest.fixture(scope="module")
def shots(tmp_path_factory, robot, traj) -> dict[str, np.ndarray]:
    """Screenshots (H, W, 3) of: the page paused at T_A and at T_B, both with the moving
    bodies hidden, the static pose q(T_B), and the autoplaying page."""
    out = tmp_path_factory.mktemp("browser")
    q_b = np.array([np.interp(T_B, traj.t, traj.q[:, i]) for i in range(robot.n)])
    camera = vm.fit_camera(robot, traj.q)  # one camera for every page, framing the motion
    pages = {
        "a": vm.static_html(traj, play=False, start_time=T_A, camera=camera),
        "b": vm.static_html(traj, play=False, start_time=T_B, camera=camera),
        "pose_b": vm.static_html(robot, q_b, camera=camera),
        "autoplay": vm.static_html(traj, camera=camera),
    }
    moving = [
        f"/meshcat/{vm.ROOT_NODE}/visuals/{g.name}"
        for g in robot.visual_model.geometryObjects
        if g.parentJoint != 0
    ]
    pages["a_hidden"] = hide(pages["a"], moving)
    pages["b_hidden"] = hide(pages["b"], moving)
    images = {}
    for name, html in pages.items():
        page = out / f"{name}.html"
        page.write_text(html, encoding="utf-8")
        images[name] = screenshot(page, out / f"{name}.png", out / f"profile-{name}")
    return images


def hide(html: str, paths: list[str]) -> str:
    """The page with extra commands, run last, that make ``paths`` invisible."""
    js = "".join(
        f'viewer.handle_command({{type: "set_property", path: "{p}", '
        'property: "visible", value: false});'
        for p in paths
    )
    head, sep, tail = html.rpartition("</script>")
    assert sep, "the page has no script"
    return head + js + "\n" + sep + tail


def screenshot(page: Path, png: Path, profile: Path) -> np.ndarray:
    image_module = pytest.importorskip("PIL.Image")
    cmd = [
        CHROMIUM,
        *FLAGS,
        f"--user-data-dir={profile}",
        f"--window-size={WIDTH},{HEIGHT}",
        f"--virtual-time-budget={BUDGET_MS}",
        f"--screenshot={png}",
        page.as_uri(),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and png.exists(), f"chromium failed: {out.stderr[-2000:]}"
    with image_module.open(png) as img:
        rgb = np.asarray(img.convert("RGB"), dtype=np.int16)
    assert rgb.shape == (HEIGHT, WIDTH, 3), rgb.shape
    return rgb


def changed(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x - y), axis=2) > PIXEL_DELTA


def bounding_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return rows[0], rows[-1], cols[0], cols[-1]


@pytest.mark.parametrize("name", ["a", "b"])
def test_robot_is_drawn_and_framed(shots, name):
    robot_px = changed(shots[name], shots[f"{name}_hidden"])
    count = int(robot_px.sum())
    assert count >= MIN_ROBOT_PIXELS, f"page {name}: the robot covers only {count} pixels"
    top, bottom, left, right = bounding_box(robot_px)
    assert 0 < top and bottom < HEIGHT - 1, f"page {name}: robot cut at the top or bottom"
    assert 0 < left and right < WIDTH - 1, f"page {name}: robot cut at a side"
    assert bottom - top > 0.2 * HEIGHT, f"page {name}: robot only {bottom - top} px tall"
    # the page is not a blank canvas: WebGL drew the background gradient
    assert np.ptp(shots[name][:, :, 2]) > 40


def test_two_instants_differ_where_the_robot_moves(shots):
    motion = changed(shots["a"], shots["b"])
    count = int(motion.sum())
    assert count >= MIN_MOTION_PIXELS, f"frames at {T_A} s and {T_B} s differ in {count} px"
    robot_a = changed(shots["a"], shots["a_hidden"])
    robot_b = changed(shots["b"], shots["b_hidden"])
    inside = motion & (robot_a | robot_b)
    assert inside.sum() >= 0.95 * count, "pixels changed away from the robot"


def test_animation_at_t_looks_like_the_pose_at_t(shots):
    robot_px = int(changed(shots["b"], shots["b_hidden"]).sum())
    mismatch = int(changed(shots["b"], shots["pose_b"]).sum())
    assert mismatch <= MAX_POSE_MISMATCH * robot_px, (
        f"animation at {T_B} s and pose q({T_B}) differ in {mismatch} px (robot: {robot_px} px)"
    )
    assert int(changed(shots["a"], shots["pose_b"]).sum()) >= MIN_MOTION_PIXELS


def test_autoplay_moves_the_robot(shots):
    moved = int(changed(shots["autoplay"], shots["a"]).sum())
    assert moved >= MIN_MOTION_PIXELS, f"after {BUDGET_MS} ms of play only {moved} px changed"
