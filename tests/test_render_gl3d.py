"""The 3D view (OpenGL through EGL) draws what the frame says, where the 2D view does.

Needs an EGL driver (Mesa's llvmpipe does: Debian's libegl-mesa0 and libgl1-mesa-dri);
without one these tests skip and say why.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from recording_helpers import wander_run

from khsim.base.body import BODY_HEIGHT_MM, BODY_RADIUS_MM
from khsim.base.palette import robot_color_bgr
from khsim.sim.scenario import Obstacle, RobotSpec, Scenario
from khsim.sinks.render.frame import FrameBuilder
from khsim.sinks.render.png import encode_png, png_dpi
from khsim.sinks.render.topdown import TopDownRenderer

pytest.importorskip("moderngl")
from khsim.sinks.render.gl3d import GL3DRenderer, RenderError  # noqa: E402

SCENE = Scenario(
    "test-table",
    1000.0,
    800.0,
    obstacles=(
        Obstacle(((400.0, 300.0), (600.0, 300.0), (600.0, 500.0), (400.0, 500.0)), height=60.0),
    ),
    robots=(RobotSpec((150.0, 150.0, 0.0), (850.0, 650.0)), RobotSpec((850.0, 150.0, 90.0))),
)
POSES = [(300.0, 650.0, 0.4), (720.0, 180.0, math.pi / 2)]


def _renderer(*args, **kw) -> GL3DRenderer:
    try:
        return GL3DRenderer(*args, **kw)
    except RenderError as err:
        pytest.skip(str(err))


def _frame(poses, t: float = 1.0, proximity: bool = False):
    b = FrameBuilder(SCENE)
    b.apply(
        "/robots/poses",
        {
            "robots": [0, 1],
            "x_mm": [p[0] for p in poses],
            "y_mm": [p[1] for p in poses],
            "heading_rad": [p[2] for p in poses],
        },
        t,
    )
    if proximity:
        b.apply("/robots/proximity", {"robots": [0, 1], "values": [[900] * 8, [30] * 8]}, t)
    return b.frame()


def _robot_mask(img: np.ndarray, i: int) -> np.ndarray:
    """Pixels of robot ``i``'s body colour (blue for 0, orange for 1), lit or not."""
    b, _, r = (img[..., k].astype(int) for k in range(3))
    assert robot_color_bgr(0)[0] > robot_color_bgr(0)[2] and robot_color_bgr(1)[2] > 200
    return (b - r > 50) if i == 0 else (r - b > 100)


def _bbox_centre(mask: np.ndarray, near: np.ndarray, window: float) -> np.ndarray:
    """Centre of the bounding box of ``mask`` within ``window`` px of ``near``."""
    rows, cols = np.nonzero(mask)
    keep = (np.abs(cols - near[0]) < window) & (np.abs(rows - near[1]) < window)
    assert keep.sum() > 50, "the robot is not in the image"
    cols, rows = cols[keep], rows[keep]
    return np.array([(cols.min() + cols.max()) / 2, (rows.min() + rows.max()) / 2])


@pytest.mark.parametrize("size", [(640, 360), (1920, 1080)])
def test_top_camera_puts_robots_where_the_2d_view_does(size: tuple[int, int]) -> None:
    frame = _frame(POSES)
    flat = TopDownRenderer(SCENE, *size, show_trails=False)  # (trails share the colours)
    img2d = flat.render(frame).copy()
    gl = _renderer(SCENE, *size, camera="top", show_trails=False)
    img3d = gl.render(frame).copy()
    centres = np.array([p[:2] for p in POSES])
    expected = flat.to_px(centres)
    # the projection of the robot centres agrees with the 2D layout
    assert np.allclose(gl.project(centres, BODY_HEIGHT_MM), expected, atol=0.01)
    radius_px = BODY_RADIUS_MM * flat.scale
    for i in range(2):
        found3d = _bbox_centre(_robot_mask(img3d, i), expected[i], 2 * radius_px)
        found2d = _bbox_centre(_robot_mask(img2d, i), expected[i], 2 * radius_px)
        assert np.abs(found3d - expected[i]).max() <= 2.0, (i, found3d, expected[i])
        assert np.abs(found3d - found2d).max() <= 2.0, (i, found3d, found2d)


@pytest.mark.parametrize("quality", ["video", "still"])
def test_perspective_camera_projects_robots_where_they_are_drawn(quality: str) -> None:
    frame = _frame(POSES)
    gl = _renderer(SCENE, 1280, 720, camera="fixed", quality=quality, show_trails=False)
    img = gl.render(frame)
    a = np.linspace(0, 2 * np.pi, 73)
    ring = np.column_stack([np.cos(a), np.sin(a)]) * BODY_RADIUS_MM
    for i, (x, y, _) in enumerate(POSES):
        # the body's outline: its coloured side from 22 % of its height to its top
        outline = np.concatenate(
            [gl.project(ring + (x, y), z) for z in (0.22 * BODY_HEIGHT_MM, BODY_HEIGHT_MM)]
        )
        lo, hi = outline.min(axis=0), outline.max(axis=0)
        found = _bbox_centre(_robot_mask(img, i), (lo + hi) / 2, (hi - lo).max())
        assert np.abs(found - (lo + hi) / 2).max() <= 2.5, (i, found, (lo + hi) / 2)


def test_frames_are_lit_shadowed_and_carry_the_hud() -> None:
    gl = _renderer(SCENE, 960, 540, camera="top")
    img = gl.render(_frame(POSES, proximity=True)).copy()
    px = lambda x, y, z=0.0: tuple(  # noqa: E731 - (column, row) of a world point
        int(round(v)) for v in gl.project(np.array([[x, y]]), z)[0]
    )
    table_far = img[px(150, 450)[1], px(150, 450)[0]].astype(int)
    assert img.std() > 20 and table_far.mean() > 180  # a lit table, not a blank frame
    # the obstacle's shadow falls to the north-east (the lamp is south-west, high)
    col, row = px(610, 510)
    assert img[row, col].astype(int).mean() < table_far.mean() - 40
    # a robot's own shadow, on the same side of it; the other side stays lit
    x, y, _ = POSES[1]
    lit = img[px(x - 45, y - 45)[1], px(x - 45, y - 45)[0]].astype(int).mean()
    dark = img[px(x + 30, y + 40)[1], px(x + 30, y + 40)[0]].astype(int).mean()
    assert dark < lit - 25, (dark, lit)
    # IR rays: robot 0 reads 900 everywhere (red), robot 1 reads 30 (grey)
    x, y, h = POSES[0]
    ox, oy = x + BODY_RADIUS_MM * math.cos(h + 0.227), y + BODY_RADIUS_MM * math.sin(h + 0.227)
    a = h + math.radians(10.0)  # the sensor at 13 degrees looks 10 degrees off the heading
    ray = img[px(ox + 30 * math.cos(a), oy + 30 * math.sin(a), 13.5)[::-1]].astype(int)
    assert ray[2] > ray[0] + 60, ray
    # the legend's robot dots in the robots' own colours, the title in white
    hud = gl.hud
    cy = hud.top + int(8 * hud.ui) + int(10 * hud.ui) + int(30 * hud.ui) // 2
    cx = hud.width - hud.margin - int(150 * hud.ui) + int(20 * hud.ui)
    assert tuple(img[cy, cx]) == robot_color_bgr(0)
    assert (img[: hud.top].min(axis=2) > 230).sum() > 100  # title and step line


def test_moving_robots_leave_no_ghosts() -> None:
    """The fast path redraws only rectangles: after a run of frames its image matches
    a fresh renderer's of the last frame (trails grown piece by piece included)."""
    gl = _renderer(SCENE, 800, 450, camera="fixed")
    poses = np.array(POSES)
    b = FrameBuilder(SCENE)

    def step(t: float) -> np.ndarray:
        message = {"robots": [0, 1], "x_mm": list(poses[:, 0]), "y_mm": list(poses[:, 1]),
                   "heading_rad": list(poses[:, 2])}  # fmt: skip
        b.apply("/robots/poses", message, t)
        return gl.render(b.frame()).copy()

    for k in range(40):
        poses[:, 0] += 6.0 * np.cos(poses[:, 2])
        poses[:, 1] += 6.0 * np.sin(poses[:, 2])
        step(0.1 * k)
    was = poses[0, :2].copy()
    poses[0, :2] = (150.0, 420.0)  # a jump (a teleport): last frame's rectangle is left alone
    last = step(4.0)
    fresh = _renderer(SCENE, 800, 450, camera="fixed").render(b.frame())
    diff = np.abs(last.astype(int) - fresh.astype(int)).max(axis=2)
    assert (diff > 48).mean() < 0.0005, (diff > 48).sum()
    # where robot 0 was, the table again (no ghost left behind)
    col, row = np.round(gl.project(np.array([was]), BODY_HEIGHT_MM)[0]).astype(int)
    assert not _robot_mask(last[row - 3 : row + 4, col - 3 : col + 4], 0).any()


def test_follow_and_orbit_cameras_keep_the_robot_in_view() -> None:
    frame = _frame(POSES)
    follow = _renderer(SCENE, 640, 360, camera="follow", follow=1)
    img = follow.render(frame)
    m = follow.camera.matrix(frame)
    centre = follow.camera.to_px(m, np.array([[*POSES[1][:2], BODY_HEIGHT_MM]]))[0]
    assert abs(centre[0] - 320) < 40 and 0 < centre[1] < 360
    assert _robot_mask(img, 1).sum() > 500  # up close: a big orange body
    orbit = _renderer(SCENE, 640, 360, camera="orbit", orbit_period_s=8.0)
    a = orbit.camera.matrix(_frame(POSES, t=0.0))
    b = orbit.camera.matrix(_frame(POSES, t=2.0))
    assert not np.allclose(a, b)  # a quarter turn later


def test_png_stills_carry_their_print_resolution() -> None:
    img = np.zeros((10, 20, 3), np.uint8)
    assert png_dpi(encode_png(img)) is None
    assert png_dpi(encode_png(img, 300)) == pytest.approx(300, abs=0.01)


@pytest.mark.slow
def test_replay_3d_stills_at_300_dpi_and_clear_errors(tmp_path: Path) -> None:
    _renderer(SCENE, 64, 64)  # skips without EGL
    rec = str(wander_run())
    out = tmp_path / "stills"
    cmd = [sys.executable, "-m", "khsim", "replay", rec, "--stills", str(out), "--size",
           "640x360", "--view", "3d", "--dpi", "300", "--stills-count", "2", "--no-progress"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 2
    assert all(png_dpi(p.read_bytes()) == pytest.approx(300, abs=0.01) for p in pngs)
    bad = [sys.executable, "-m", "khsim", "replay", rec, "--stills", str(tmp_path / "x"),
           "--camera", "orbit"]  # fmt: skip
    done = subprocess.run(bad, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "khsim: error: --camera" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("quality", ["video", "still"])
def test_shadow_edges_are_soft_ramps(quality: str) -> None:
    """Across the obstacle's shadow edge the table brightens monotonically through
    several intermediate levels: soft, and no bands (a hard-edged or nearest-texel
    shadow map fails this)."""
    gl = _renderer(SCENE, 1920, 1080, camera="top", quality=quality, show_legend=False)
    img = gl.render(_frame(POSES)).astype(int).mean(axis=2)
    # the row y = 400 mm east of the obstacle (x = 600): shadowed, then lit ~21 mm on
    xs = np.arange(602.0, 650.0, 0.25)
    px = np.round(gl.project(np.column_stack([xs, np.full_like(xs, 400.0)]), 0.0)).astype(int)
    cols = np.unique(px[:, 0])
    profile = img[px[0, 1], cols]
    dark, lit = profile[:3].mean(), profile[-3:].mean()
    assert lit - dark > 40, (dark, lit)
    assert np.all(np.diff(profile) >= -2), profile  # no band: never darker again
    between = ((profile > dark + 8) & (profile < lit - 8)).sum()
    assert between >= 3, profile  # a ramp, not a step


@pytest.mark.parametrize("camera", ["top", "fixed"])
def test_movable_objects_are_drawn_where_they_are_and_follow_them(camera: str) -> None:
    """The foraging table's cylinders: dark discs at their poses (where the 2D view puts
    them, seen from above), gone from where they were once moved, a lifted one drawn
    above the table; the fixed camera's fast path restores where they were."""
    from khsim.sim.scenario import load_scenario

    scenario = load_scenario("foraging")
    builder = FrameBuilder(scenario)
    frame = builder.frame()
    assert frame.objects is not None and len(frame.objects) >= 3
    gl = _renderer(scenario, 960, 720, camera=camera, show_trails=False, show_rays=False)
    flat = TopDownRenderer(scenario, 960, 720, show_trails=False)
    first = gl.render(frame).copy()
    xy = frame.objects[:3, :2].copy()
    tops = [o.height for o in scenario.objects[:3]]
    where = np.array([gl.project(xy[k : k + 1], tops[k])[0] for k in range(3)])
    if camera == "top":  # seen from above, the 2D layout, within a pixel
        assert np.abs(gl.project(xy, 0.0) - flat.to_px(xy)).max() <= 1.0
    dark = [first[int(r), int(c)].max() for c, r in where]
    assert max(dark) < 90, dark  # grey 25, lit: dark, against the light table
    moved = frame.copy()
    moved.objects[:3, 0] += 150.0  # pushed 150 mm east
    second = gl.render(moved).copy()
    left = [second[int(r), int(c)].max() for c, r in where]
    assert min(left) > 150, left  # the table again: nothing left behind
    lifted = frame.copy()
    lifted.objects[0, 2] += 60.0  # held above the table, as the gripper does
    third = gl.render(lifted).copy()
    high = gl.project(xy[:1], tops[0] + 60.0)[0]
    assert third[int(high[1]), int(high[0])].max() < 90
    gl.close()
