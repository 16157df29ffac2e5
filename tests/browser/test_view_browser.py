"""``khsim view`` in a real headless Chromium (Debian's, driven by Playwright for Python):
the page loads cleanly, draws robots where the simulation has them, and its game controls
(pause, single tick, drag to teleport, keys to drive, right-click goals), edit mode and
playback do what they say, checked against the simulation and the recording themselves.

One browser for the whole module; each test gets its own page and its own world.
Set ``KHSIM_DOCS_SCREENSHOT=1`` to refresh ``docs/img/view.png`` from this run.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from khsim.sinks.view.browser import chromium, unavailable

REASON = unavailable()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"browser tests: {REASON}")

SCENE = {
    "name": "view-test",
    "arena": {"width": 1000, "height": 700},
    "obstacle": [
        {"polygon": [[600, 200], [800, 200], [800, 400], [600, 400]]},
        {"polygon": [[250, 420], [380, 420], [315, 560]]},
    ],
    "robot": [
        {"start": [200, 200, 0], "goal": [880, 600]},
        {"start": [150, 500, 90], "goal": [500, 120]},
        {"start": [470, 600, 180], "goal": [900, 120]},
    ],
    "light": [{"position": [920, 300]}],
}
DOCS_IMAGE = Path(__file__).resolve().parents[2] / "docs" / "img" / "view.png"


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium(1100, 700) as context:
        yield context


@dataclass
class Tab:
    page: Any
    errors: list[str]

    def snapshot(self) -> dict:
        return self.page.evaluate("window.khsim.snapshot()")

    def wait(self, js: str, timeout: float = 15.0) -> None:
        self.page.wait_for_function(
            f"() => {{ const s = window.khsim && window.khsim.snapshot(); return !!(s && ({js})); }}",
            timeout=timeout * 1000,
        )

    def drawn(self) -> None:
        """Wait until the page has drawn what it knows now (its next frame)."""
        n = self.page.evaluate("window.khsim.redraw()")
        self.page.wait_for_function(f"() => window.khsim.stats.frames > {n}")

    def client_xy(self, x: float, y: float) -> tuple[float, float]:
        return tuple(self.page.evaluate(f"window.khsim.toClient({x}, {y})"))

    def pixel_at_mm(self, x: float, y: float) -> list[int]:
        return self.page.evaluate(
            f"(() => {{ const p = window.khsim.toPx({x}, {y}); return window.khsim.pixel(p[0], p[1]); }})()"
        )


@pytest.fixture
def tab(browser: Any) -> Iterator[Tab]:
    page = browser.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield Tab(page, errors)
    page.close()


@dataclass
class World:
    server: Any  # firmware_emu.server.Server
    view: Any  # khsim.cli.view_options.LiveView
    session: Any
    url: str

    def poses(self) -> np.ndarray:
        return self.server.call(lambda sim: sim.poses())


@contextlib.contextmanager
def live_world(tmp_path: Path, scene: dict = SCENE) -> Iterator[World]:
    """The served world (realtime clock, in-process links), recorded, with a live view."""
    from firmware_emu.server import Server
    from khsim.cli.view_options import LiveView
    from khsim.sinks.recording.session import record_run

    server = Server.from_scenario(scene, transport="inproc", clock="realtime", baud=9600)
    view = LiveView(server.sim.scenario, server=server, port=0)
    try:
        url = view.start()
        with record_run(
            server.sim, tmp_path / "run.mcap", server=server, clock_mode="realtime",
            sinks=[view.sink],
        ) as session:  # fmt: skip
            server.start()
            try:
                yield World(server, view, session, url)
            finally:
                server.stop()
    finally:
        view.close()
        server.close()


def _open(tab: Tab, url: str) -> None:
    tab.page.goto(url)
    tab.wait("s.n > 0 && s.seq > 0 && s.connected")


def _robot_rgb(i: int) -> list[int]:
    from khsim.base.palette import robot_color_rgb

    return [round(c * 255) for c in robot_color_rgb(i)]


def _assert_robot_drawn(tab: Tab, i: int, pose: np.ndarray) -> None:
    """The canvas pixel half a radius behind robot ``i``'s centre has its colour."""
    x, y, h = pose
    tab.drawn()
    px = tab.pixel_at_mm(x - 17.5 * math.cos(h), y - 17.5 * math.sin(h))
    assert np.abs(np.array(px[:3]) - _robot_rgb(i)).max() <= 3, (i, px, _robot_rgb(i))


def _events(world: World, kind: str) -> list[dict]:
    with world.view.state.lock:
        return [e for e in world.view.state.events if e["kind"] == kind]


def _until(predicate: Any, timeout: float = 10.0) -> Any:
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > end:
            return value
        time.sleep(0.02)


# ---------------------------------------------------------------------- live


def test_page_loads_clean_and_draws_robots_where_the_simulation_has_them(
    tab: Tab, tmp_path: Path
) -> None:
    with live_world(tmp_path) as world:
        _open(tab, world.url)
        poses = world.poses()  # nobody drives: the robots stand where they are
        tab.wait(f"s.seq > {tab.snapshot()['seq'] + 2}")
        shown = np.array(tab.snapshot()["poses"]).reshape(-1, 3)
        assert np.allclose(shown, poses, atol=1e-3)
        for i, pose in enumerate(poses):
            _assert_robot_drawn(tab, i, pose)
        table = tab.pixel_at_mm(130, 660)  # an empty corner of the table (off the grid)
        assert table[:3] == [238, 234, 226]
        obstacle = tab.pixel_at_mm(700, 300)
        assert obstacle[:3] == [78, 84, 92]
        # nobody holds a link and nothing was started from the page: the badge says so
        assert tab.page.locator("#run-state").inner_text() == "idle: nobody drives"
    assert tab.errors == []


def test_pause_stops_sim_time_a_tick_steps_it_and_resume_restarts_it(
    tab: Tab, tmp_path: Path
) -> None:
    with live_world(tmp_path) as world:
        _open(tab, world.url)
        tab.page.keyboard.press(" ")
        tab.wait("s.paused")
        assert world.server.paused
        ticks = world.server.call(lambda sim: sim.ticks)
        time.sleep(0.3)
        assert world.server.call(lambda sim: sim.ticks) == ticks  # time stands still
        tab.page.keyboard.press(".")
        assert _until(lambda: world.server.call(lambda sim: sim.ticks) == ticks + 1)
        tab.page.keyboard.press(" ")
        tab.wait("!s.paused")
        assert _until(lambda: world.server.call(lambda sim: sim.ticks) > ticks + 5)
        kinds = [e["kind"] for e in world.view.state.events]
        assert kinds.count("paused") == 1 and kinds.count("resumed") == 1
        assert "stepped" in kinds
    from khsim.sinks.recording.reader import open_recording

    logged = [m.data["name"] for m in open_recording(tmp_path / "run.mcap").messages(["/log"])]
    for kind in ("paused", "stepped", "resumed"):  # every control is in the recording
        assert f"khsim.event.{kind}" in logged
    assert tab.errors == []


def test_dragging_a_robot_teleports_it_in_the_simulation(tab: Tab, tmp_path: Path) -> None:
    with live_world(tmp_path) as world:
        _open(tab, world.url)
        x, y, h = world.poses()[0]
        tab.page.mouse.move(*tab.client_xy(x, y))
        tab.page.mouse.down()
        tab.page.mouse.move(*tab.client_xy(x + 150, y + 40), steps=5)
        drop = tab.client_xy(x + 150, y + 40)
        target = tab.page.evaluate(f"window.khsim.clientToMm({drop[0]}, {drop[1]})")
        tab.page.mouse.up()
        one_px = 1.0 / tab.page.evaluate("window.khsim.toPx(1, 0)[0] - window.khsim.toPx(0, 0)[0]")
        # (mouse events carry whole pixels: the robot lands within a pixel of the drop)
        moved = _until(lambda: np.hypot(*(world.poses()[0, :2] - target)) < one_px)
        assert moved, (world.poses()[0], target)
        assert world.poses()[0, 2] == pytest.approx(h, abs=1e-3)  # heading kept
        tab.wait(f"Math.abs(s.poses[0] - {target[0]}) < {one_px}")
        _assert_robot_drawn(tab, 0, world.poses()[0])
        assert [e["robot"] for e in _events(world, "teleport")] == [0]
    assert tab.errors == []


def test_arrow_key_drives_the_selected_robot_unless_a_client_holds_its_link(
    tab: Tab, tmp_path: Path
) -> None:
    with live_world(tmp_path) as world:
        _open(tab, world.url)
        start = world.poses()
        tab.page.mouse.click(*tab.client_xy(*start[1, :2]))  # select robot 1 (heading +y)
        tab.wait("s.selected === 1")
        tab.page.keyboard.down("ArrowUp")
        assert _until(lambda: world.poses()[1, 1] > start[1, 1] + 10)
        tab.page.keyboard.up("ArrowUp")
        assert _until(lambda: world.server.call(lambda sim: sim.robots[1].wheel_speeds) == (0, 0))
        assert abs(world.poses()[1, 0] - start[1, 0]) < 3  # straight ahead, not sideways
        assert [e["robot"] for e in _events(world, "drive")][:1] == [1]

        client = world.server.client(2)  # someone's program holds robot 2's link
        try:
            tab.wait("s.held[2] === 1")
            tab.page.mouse.click(*tab.client_xy(*start[2, :2]))
            tab.wait("s.selected === 2")
            note = tab.page.locator("#link-note")
            note.wait_for(state="visible")
            assert "a client holds robot 2" in note.inner_text()
            tab.page.keyboard.down("ArrowUp")
            time.sleep(0.4)
            tab.page.keyboard.up("ArrowUp")
            assert np.hypot(*(world.poses()[2, :2] - start[2, :2])) < 0.5  # not driven
            assert [e["robot"] for e in _events(world, "drive")].count(2) == 0
        finally:
            client.close()
    assert tab.errors == []


def test_right_click_sets_the_selected_robots_goal_as_an_event(tab: Tab, tmp_path: Path) -> None:
    with live_world(tmp_path) as world:
        _open(tab, world.url)
        x, y, _ = world.poses()[0]
        tab.page.mouse.click(*tab.client_xy(x, y))
        tab.wait("s.selected === 0")
        tab.page.mouse.click(*tab.client_xy(450, 300), button="right")
        assert _until(lambda: _events(world, "goal"))
        (event,) = _events(world, "goal")
        assert event["robot"] == 0 and "recorded only" in event["text"]
        tab.wait("Math.abs(s.goals[0][0] - 450) < 3 && Math.abs(s.goals[0][1] - 300) < 3")
        tab.page.mouse.click(*tab.client_xy(700, 300), button="right")  # inside the obstacle
        toast = tab.page.locator("#toast")
        toast.wait_for(state="visible")
        assert "robot[0].goal" in toast.inner_text() and "inside obstacle[0]" in toast.inner_text()
        assert len(_events(world, "goal")) == 1
        tab.page.keyboard.press("e")  # edit a copy of the table while the run goes on
        tab.page.wait_for_function(
            "() => document.querySelector('#ed-status').textContent.startsWith('valid: 2 obstacles, 3 robots')"
        )
        tab.page.keyboard.press("e")
        tab.wait("!s.editing")
    assert tab.errors == []


def test_ten_tabs_at_once_and_one_closed_mid_run(browser: Any, tmp_path: Path) -> None:
    with live_world(tmp_path) as world:
        pages = [browser.new_page() for _ in range(10)]
        try:
            # ten Chromium tabs load a 2-core machine: generous waits (counts, not timings)
            for page in pages:
                page.goto(world.url, timeout=120_000)
            for page in pages:
                page.wait_for_function("() => window.khsim.snapshot().seq > 0", timeout=120_000)
            assert _until(lambda: len(world.view.server.tabs) == 10, timeout=60)
            pages.pop(3).close()
            assert _until(lambda: len(world.view.server.tabs) == 9, timeout=60)
            seq = world.view.state.seq
            for page in pages:
                page.wait_for_function(
                    f"() => window.khsim.snapshot().seq > {seq}", timeout=120_000
                )
        finally:
            for page in pages:
                page.close()


def test_wander_run_view_pauses_between_ticks_and_screenshot(tab: Tab, tmp_path: Path) -> None:
    """``khsim run --view``: the plain simulation paused through the run loop's control;
    and the picture for docs/view.md (robots wandering, trails, a selected robot's panel)."""
    from khsim.cli.view_options import LiveView
    from khsim.sim.scenario import load_scenario
    from khsim.sim.simulation import Simulation
    from khsim.sim.wander import Wanderer
    from khsim.sinks.live.loop_control import LoopControl
    from khsim.sinks.recording.session import record_run

    scene = {**SCENE, "robot": [*SCENE["robot"], {"start": [850, 550, 200]}]}
    sim = Simulation(load_scenario(scene), seed=3)
    sim.add_tick_callback(Wanderer(sim))
    control = LoopControl(sim, speedup=1.0)
    view = LiveView(sim.scenario, server=control, port=0)
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            sim.step(control.take(10) * 0.01)
        control.done()

    try:
        url = view.start()
        with record_run(sim, None, sinks=[view.sink], server=control):
            runner = threading.Thread(target=loop)
            runner.start()
            try:
                _open(tab, url)
                tab.page.keyboard.press("+")
                tab.wait("s.speed === 2")
                tab.page.keyboard.press("+")
                tab.wait("s.speed === 4")  # paced at 4x real time
                tab.wait("s.t > 5", timeout=30)
                tab.page.keyboard.press(" ")
                tab.wait("s.paused")
                frozen = sim.ticks
                time.sleep(0.3)
                assert sim.ticks == frozen
                x, y, _ = tab.snapshot()["poses"][:3]
                tab.page.mouse.click(*tab.client_xy(x, y))
                tab.wait("s.selected === 0")
                tab.page.locator("#help").evaluate("el => el.hidden = true")
                shot = tmp_path / "view.png"
                tab.page.screenshot(path=str(shot))
                assert shot.stat().st_size > 10_000
                if os.environ.get("KHSIM_DOCS_SCREENSHOT"):
                    DOCS_IMAGE.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(shot, DOCS_IMAGE)
                tab.page.keyboard.press(" ")
                tab.wait("!s.paused")
                assert _until(lambda: sim.ticks > frozen + 5)
            finally:
                stop.set()
                control.resume()  # (a paused loop would hold the runner)
                runner.join()
    finally:
        view.close()
        sim.close()
    assert tab.errors == []


# ---------------------------------------------------------------------- edit


def test_edited_scenario_saved_from_the_page_loads_and_validates(tab: Tab, tmp_path: Path) -> None:
    from khsim.cli import main as khsim_main
    from khsim.sim.scenario import load_scenario
    from khsim.sinks.view.server import ViewServer

    server = ViewServer("edit", port=0, save_dir=tmp_path)
    url = server.start()
    try:
        tab.page.goto(url)
        tab.wait("s.editing && !window.khsim.editBusy()")
        page = tab.page

        def tool(name: str) -> None:
            page.click(f"#tools button[data-tool={name}]")

        def click(x: float, y: float) -> None:
            page.mouse.click(*tab.client_xy(x, y))
            page.wait_for_function("() => !window.khsim.editBusy()")

        def draft() -> dict:
            return page.evaluate("window.khsim.draft()")

        tool("polygon")
        for x, y in ((300, 300), (500, 300), (500, 500), (300, 500)):
            click(x, y)
        page.keyboard.press("Enter")
        page.wait_for_function("() => window.khsim.draft().obstacle.length === 1")
        tool("robot")
        click(150, 150)
        page.wait_for_function("() => window.khsim.draft().robot.length === 1")
        click(400, 400)  # inside the new obstacle: refused, with the validator's reason
        status = page.locator("#ed-status")
        page.wait_for_function(
            "() => document.querySelector('#ed-status').textContent.startsWith('refused')"
        )
        assert (
            "robot[1].start" in status.inner_text() and "inside obstacle[0]" in status.inner_text()
        )
        bubble = page.locator("#bubble")
        assert bubble.is_visible() and "inside obstacle[0]" in bubble.inner_text()
        box = bubble.bounding_box()
        near = tab.client_xy(400, 400)  # the bubble sits next to the refused robot
        assert abs(box["x"] + box["width"] / 2 - near[0]) < 5 and box["y"] < near[1]
        assert len(draft()["robot"]) == 1
        tool("goal")
        click(800, 650)
        assert draft()["robot"][0]["goal"] == pytest.approx([800, 650], abs=2.0)
        tool("lamp")
        click(700, 150)
        page.fill("#ed-width", "1200")
        page.locator("#ed-width").dispatch_event("change")
        page.wait_for_function("() => window.khsim.draft().arena.width === 1200")
        page.fill("#ed-width", "450")  # would leave the obstacle outside the table
        page.locator("#ed-width").dispatch_event("change")
        page.wait_for_function(
            "() => document.querySelector('#ed-status').textContent.startsWith('refused')"
        )
        assert (
            "obstacle[0].polygon" in status.inner_text()
            and "outside the arena" in status.inner_text()
        )
        assert draft()["arena"]["width"] == 1200
        assert page.locator("#ed-width").input_value() == "1200"
        page.fill("#ed-file", "drawn")
        page.click("#ed-save")
        page.wait_for_function(
            "() => document.querySelector('#ed-saved').textContent.startsWith('saved')"
        )
    finally:
        server.close()
    saved = load_scenario(tmp_path / "drawn.toml")
    assert (saved.width, saved.height) == (1200, 800)
    assert len(saved.obstacles) == 1 and len(saved.lights) == 1
    assert saved.robots[0].start[:2] == pytest.approx((150, 150), abs=2.0)
    assert saved.robots[0].goal == pytest.approx((800, 650), abs=2.0)
    assert khsim_main(["check", str(tmp_path / "drawn.toml")]) == 0
    assert tab.errors == []


# ---------------------------------------------------------------------- playback


def _recorded_run(path: Path) -> None:
    """3 s of wandering, with an event at 1.2 s."""
    from khsim.base import events
    from khsim.sim.scenario import load_scenario
    from khsim.sim.simulation import Simulation
    from khsim.sim.wander import Wanderer
    from khsim.sinks.recording.session import record_run

    sim = Simulation(load_scenario(SCENE), seed=1)
    sim.add_tick_callback(Wanderer(sim))
    try:
        with record_run(sim, path, seed=1):
            sim.step(1.2)
            events.emit("safety_stop", "stopped by its bumper", robot=2, t_sim=sim.time)
            sim.step(1.8)
    finally:
        sim.close()


def _playback(path: Path) -> Any:
    from khsim.sinks.view.playback import load_timeline
    from khsim.sinks.view.server import ViewServer

    timeline = load_timeline(path)
    server = ViewServer("playback", scenario=timeline.scenario, timeline=timeline, port=0)
    server.start()
    return server


def test_playback_seek_shows_the_poses_recorded_at_that_time(tab: Tab, tmp_path: Path) -> None:
    from khsim.sinks.recording.reader import open_recording

    path = tmp_path / "wander.mcap"
    _recorded_run(path)
    tf = [m for m in open_recording(path).messages(["/tf"]) if m.t <= 1.5]
    expected = np.array(
        [
            (t["translation"]["x"] * 1000, t["translation"]["y"] * 1000,
             2 * math.atan2(t["rotation"]["z"], t["rotation"]["w"]))
            for t in tf[-1].data["transforms"]
        ]
    )  # fmt: skip
    server = _playback(path)
    try:
        tab.page.goto(server.url)
        tab.wait("s.mode === 'playback' && s.duration > 2.9")
        tab.page.locator("#pb-seek").evaluate(
            "el => { el.value = '1.5'; el.dispatchEvent(new Event('input')); }"
        )
        tab.wait("Math.abs(s.t - 1.5) < 1e-9")
        shown = np.array(tab.snapshot()["poses"]).reshape(-1, 3)
        assert np.allclose(shown, expected, atol=1e-3)
        for i, pose in enumerate(expected):
            _assert_robot_drawn(tab, i, pose)
        tab.page.locator("#pb-seek").evaluate(
            "el => { el.value = '0'; el.dispatchEvent(new Event('input')); }"
        )
        tab.page.select_option("#pb-kind", "safety_stop")
        tab.page.click("#pb-next")
        tab.wait("Math.abs(s.t - 1.2) < 1e-6 && s.selected === 2")
        tab.page.keyboard.press(" ")
        tab.wait("s.playing && s.t > 1.3")
    finally:
        server.close()
    assert tab.errors == []


def test_playback_of_broken_and_truncated_files_says_what_is_wrong(
    tab: Tab, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not a recording\n" * 10)
    server = _playback(bad)
    try:
        tab.page.goto(server.url)
        message = tab.page.locator("#message")
        message.wait_for(state="visible")
        assert "not an MCAP file" in message.inner_text()
    finally:
        server.close()

    path = tmp_path / "wander.mcap"
    _recorded_run(path)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    server = _playback(cut)
    try:
        tab.page.goto(server.url)
        tab.wait("s.mode === 'playback' && s.duration > 0")
        assert "truncated" in tab.page.locator("#note").inner_text()
    finally:
        server.close()
    assert tab.errors == []


def test_the_page_uses_the_token_of_its_url_and_says_so_without_one(
    tab: Tab, tmp_path: Path
) -> None:
    from khsim.sinks.view.server import ViewServer

    server = ViewServer("edit", port=0, save_dir=tmp_path)
    server.start()
    try:
        tab.page.goto(server.base_url)  # no ?token=...: nothing connects, the page says why
        message = tab.page.locator("#message")
        message.wait_for(state="visible")
        assert "no session token" in message.inner_text()
        assert not server.tabs
        tab.page.goto(server.url)  # the printed URL: connected, edit mode
        tab.wait("s.mode === 'edit' && s.connected")
    finally:
        server.close()
    assert tab.errors == []


def test_playback_of_crafted_files_says_what_was_skipped_or_refused(
    tab: Tab, tmp_path: Path
) -> None:
    """A NaN pose is left out and counted in the top bar; a scenario a file could not hold
    opens the page that names the field."""
    import json

    from damaged_recordings import rewrite

    path = tmp_path / "wander.mcap"
    _recorded_run(path)
    nan_once = []

    def nan_pose(topic: str, data: bytes) -> bytes:
        if topic != "/tf" or nan_once:
            return data
        nan_once.append(1)
        return data.replace(b'"x":', b'"x":NaN,"was":', 1)

    skipped = rewrite(path, tmp_path / "nan.mcap", edit=nan_pose)
    server = _playback(skipped)
    try:
        tab.page.goto(server.url)
        tab.wait("s.mode === 'playback' && s.duration > 2.9")
        assert "1 damaged message skipped (/tf: " in tab.page.locator("#note").inner_text()
    finally:
        server.close()
    from khsim.sinks.recording.reader import open_recording

    d = json.loads(open_recording(path).attachments["scenario.json"])
    d["robots"] = [{"start": [150.0, 150.0, 0.0]}] * 20_000
    refused = rewrite(
        path, tmp_path / "crowd.mcap", attachments={"scenario.json": json.dumps(d).encode()}
    )
    server = _playback(refused)
    try:
        tab.page.goto(server.url)
        message = tab.page.locator("#message")
        message.wait_for(state="visible")
        assert "scenario.json: robot[1].start: overlaps robot[0]" in message.inner_text()
    finally:
        server.close()
    assert tab.errors == []
