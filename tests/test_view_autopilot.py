"""The page's ``start`` / ``stop`` controls on a served table (:mod:`khsim.integration.autopilot`):
only the built-in names, one at a time, never over a link a client holds; the wander
really drives the robots over their serial links, and stopping hands the links back.
Edit mode's ``apply``: robots put at the draft's starts; fixed things named, not made."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from khsim.integration.autopilot import Autopilot
from khsim.sim.scenario import load_scenario
from khsim.sinks.view.control import ServerControls, ViewCommandError
from khsim.sinks.view.edit import check, draft

SCENE = {
    "name": "autopilot-test",
    "arena": {"width": 1000, "height": 700},
    "obstacle": [{"polygon": [[600, 200], [800, 200], [800, 400], [600, 400]]}],
    "robot": [{"start": [200, 200, 0], "goal": [880, 600]}, {"start": [150, 500, 90]}],
}


@pytest.fixture
def served() -> Iterator[tuple[object, ServerControls]]:
    from firmware_emu.server import Server

    server = Server.from_scenario(SCENE, transport="inproc", clock="realtime", baud=9600)
    controls = ServerControls(server, server.sim.scenario, autopilot=Autopilot)
    server.start()
    try:
        yield server, controls
    finally:
        controls.close()
        server.close()


def _until(predicate, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def test_only_built_in_controllers_and_never_over_a_held_link(served) -> None:
    server, controls = served
    assert controls.capabilities()["start"] and controls.controllers() == ("wander", "planner")
    for bad in ("rm -rf /", None, 3, ["wander"]):
        with pytest.raises(ViewCommandError, match="no controller"):
            controls.run("start", {"controller": bad})
    with pytest.raises(ViewCommandError, match="robot 1 has no goal"):
        controls.run("start", {"controller": "planner"})
    with pytest.raises(ViewCommandError, match="no controller is running"):
        controls.run("stop", {})
    client = server.client(1)
    try:
        assert _until(lambda: controls.held()[1] == 1)
        with pytest.raises(ViewCommandError, match="a client holds robot 1's link"):
            controls.run("start", {"controller": "wander"})
    finally:
        client.close()
    assert controls.status()["controller"] is None


def test_wander_drives_over_the_links_and_stop_hands_them_back(served) -> None:
    server, controls = served
    before = server.call(lambda sim: sim.poses())
    assert controls.run("start", {"controller": "wander"}) == {"note": "wander started"}
    assert controls.status()["controller"] == "wander"
    assert _until(lambda: controls.held().all())  # clients of the links, as any program
    with pytest.raises(ViewCommandError, match="wander is running already"):
        controls.run("start", {"controller": "wander"})
    moved = lambda: np.hypot(*(server.call(lambda s: s.poses()) - before)[:, :2].T).min() > 20  # noqa: E731
    assert _until(moved)
    assert server.call(lambda sim: sim.robots[0].wheel_speeds) != (0, 0)
    controls.run("stop", {})
    assert _until(lambda: controls.status()["controller"] is None)
    assert _until(lambda: not controls.held().any())
    stopped = [(0, 0), (0, 0)]  # every robot was sent D,0,0 (the wheels ramp down to it)
    assert _until(lambda: server.call(lambda sim: [r.wheel_speeds for r in sim.robots]) == stopped)


def test_apply_puts_the_robots_at_the_drafts_starts_and_names_what_it_cannot(served) -> None:
    server, controls = served
    raw = draft(load_scenario(SCENE))
    raw["robot"][1]["start"] = [300.0, 520.0, 45.0]
    raw["robot"][0]["goal"] = [880.0, 100.0]
    raw["obstacle"][0]["polygon"][0] = [620.0, 200.0]
    scenario, _ = check(raw)
    result = controls.apply(scenario)
    assert result["not_applied"] == ["obstacles"]
    assert "2 robots put at their starts" in result["applied"]
    assert "robot 0's goal set" in result["applied"]
    pose = server.call(lambda sim: sim.poses())[1]
    assert pose[:2] == pytest.approx([300.0, 520.0], abs=0.5)
    assert pose[2] == pytest.approx(np.radians(45.0), abs=1e-3)
    fewer = check({**raw, "robot": raw["robot"][:1]})[0]
    with pytest.raises(ViewCommandError, match="robots cannot be added or removed"):
        controls.apply(fewer)


@pytest.mark.slow
def test_the_planner_heads_the_robots_for_their_goals_and_stops_between_steps(served) -> None:
    server, controls = served
    controls.set_goal(1, 500.0, 120.0)  # robot 1 had none: a right-click's goal
    goals = np.array([[880.0, 600.0], [500.0, 120.0]])

    def distance() -> np.ndarray:
        return np.hypot(*(server.call(lambda s: s.poses())[:, :2] - goals).T)

    before = distance()
    assert controls.run("start", {"controller": "planner"}) == {"note": "planner started"}
    assert _until(lambda: (distance() < before - 20).all(), timeout=120)
    controls.run("stop", {})
    assert _until(lambda: controls.status()["controller"] is None, timeout=60)
    assert _until(lambda: not controls.held().any())


def test_the_page_planners_steps_reach_the_pages_state(served) -> None:
    """LiveView hands the autopilot's executive a step hook that folds the waypoints into
    the state the page draws (its next waypoints and the top bar's planner step)."""
    from khsim.cli.view_options import LiveView

    server, _ = served
    view = LiveView(server.sim.scenario, server=server, port=0)
    try:
        autopilot = view.controls.autopilot
        assert autopilot.on_step is not None
        autopilot.on_step(3, None, [[210.0, 205.0], [160.0, 480.0]], {"optimiser": "ipso-igsa"})
        planner = view.state.planner_json()
        assert planner["waypoints"] == [[210.0, 205.0], [160.0, 480.0]]
        assert planner["step"] == 3 and planner["optimiser"] == "ipso-igsa"
    finally:
        view.close()


@pytest.mark.slow
def test_a_recorded_runs_page_planner_writes_its_steps_into_the_recording(tmp_path) -> None:
    """``khsim serve --view --record``: the planner started from the page has its steps in
    the MCAP (as a planned run's), and the page still gets them, through the recording."""
    import argparse

    from firmware_emu.server import Server
    from khsim.cli.commands._record_options import recording_for
    from khsim.sinks.recording.reader import read_messages
    from khsim.sinks.view.sink import ViewSink

    robots = [SCENE["robot"][0], {"start": [150, 500, 90], "goal": [300, 620]}]
    server = Server.from_scenario(
        {**SCENE, "robot": robots}, transport="inproc", clock="realtime", baud=9600
    )
    path = tmp_path / "page.mcap"
    args = argparse.Namespace(record=str(path), view=0, json=True)
    server.start()
    try:
        with recording_for(args, server.sim, clock_mode="realtime", server=server) as session:
            (sink,) = [s for s in session.recorder.sinks if isinstance(s, ViewSink)]
            assert sink.autopilot.start("planner") == "planner started"
            assert _until(lambda: sink.state.planner_json().get("step", 0) >= 2, timeout=120)
            sink.autopilot.stop()
            assert _until(lambda: sink.autopilot.running is None, timeout=60)
    finally:
        server.close()
    steps = [m.data for m in read_messages(path, ["/planner/steps"])]
    assert {s["robot"] for s in steps} == {0, 1} and max(s["step"] for s in steps) >= 2
