"""`khsim calibrate ir`: the user's readings fitted with the built-in model's fit, the thin
data refused, the robot profile written, checked and used by scenarios and recordings."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from cli_helpers import khsim_here

from khsim.base.body import BODY_RADIUS_MM, IR_DIRECTION_DEG, IR_POLAR_DEG
from khsim.base.errors import ScenarioError
from khsim.integration.ir_readings import load_readings, rms_against, thin_data
from khsim.sim.calibration import fit_readings, load_calibration_data
from khsim.sim.scenario import load_scenario
from khsim.sim.scenario.profile import parse_profile, profile_to_toml, read_profile
from khsim.sim.sensors.ir import calibration
from khsim.sim.simulation import Simulation

DATA = Path(__file__).parents[1] / "khsim" / "data" / "khepera2_ir_calibration.jsonl"
# A live fit against the stored one: scipy's least squares lands on slightly different
# bits on other CPUs (seen: 5e-5 in a floor, 0.45 in an amplitude of ~3e4), so fitted
# parameters are compared to 1e-3 relative, readings to 0.05 reading units.
PARAM_RTOL = 1e-3
READING_ATOL = 0.05


def khsim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "khsim", *args], capture_output=True, text=True, cwd=cwd
    )


def day_files(tmp_path: Path) -> dict[int, Path]:
    out = {}
    for line in DATA.read_text().splitlines():
        day = json.loads(line)["day"]
        out[day] = tmp_path / f"day{day}.jsonl"
        out[day].write_text(line + "\n")
    return out


def test_fit_readings_of_the_shipped_days_is_the_built_in_fit() -> None:
    """The split-out fit, given the shipped array, gives the built-in model (tolerance)."""
    data = load_calibration_data()
    cal = fit_readings(data, np.arange(data.shape[2]) * 10.0)
    ref = calibration()
    for name in ("floor", "offset_mm", "power", "gain_spread"):
        np.testing.assert_allclose(getattr(cal, name), getattr(ref, name), rtol=PARAM_RTOL)
    d = np.arange(0.0, 91.0, 5.0)
    np.testing.assert_allclose(cal.fleet_reading(d), ref.fleet_reading(d), atol=READING_ATOL)


def test_calibrate_one_day_writes_a_profile_that_fits_that_day(tmp_path: Path) -> None:
    days = day_files(tmp_path)
    proc = khsim("calibrate", "ir", days[30].name, "--out", "mine.toml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines() if line[:6].strip().isdigit()]
    assert [int(r[0]) for r in rows] == list(range(8))
    mine, builtin = np.array([[float(r[2]), float(r[3])] for r in rows]).T
    assert (mine < builtin).all()  # fitted to this robot, it beats the fleet's model
    prof = read_profile(tmp_path / "mine.toml")
    assert prof.name == "mine" and len(prof.sha256) == 64
    readings = load_readings([str(days[30])])
    np.testing.assert_allclose(rms_against(prof.ir, readings), mine, atol=0.051)  # printed .1f
    assert (prof.ir.gain_spread == 0).all() and np.isnan(prof.ir.day_std).all()  # one day
    # written floats read back to the same bits
    again = parse_profile(profile_to_toml(prof.ir, "mine", ["day30.jsonl"]), "again")
    assert again.ir.amplitude.tobytes() == prof.ir.amplitude.tobytes()


def test_an_existing_out_is_not_replaced(tmp_path: Path) -> None:
    days = day_files(tmp_path)
    (tmp_path / "mine.toml").write_text("keep")
    proc = khsim("calibrate", "ir", str(days[3]), "--out", "mine.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "already exists" in proc.stderr
    assert "Traceback" not in proc.stderr and (tmp_path / "mine.toml").read_text() == "keep"


def _day(values_per_sensor: list[list[int]]) -> str:
    return json.dumps({"day": 1, **{f"sensor{k}": v for k, v in enumerate(values_per_sensor)}})


GOOD = [1020, 300, 160, 110, 90, 80, 75, 72, 70, 70]


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        ([1020, 300, 160], "sensor 3: too few distances (3; at least 5)"),
        ([1020] * 10, "sensor 3: saturated (1020) at every distance"),
        (GOOD[::-1], "sensor 3: not monotone"),
        ([1020, 300, 160, 110, 300, 80, 75, 72, 70, 70], "rises by 190 from distance 3 to 4"),
    ],
)
def test_thin_data_is_refused_sensor_by_sensor(tmp_path: Path, bad, reason) -> None:
    path = tmp_path / "thin.jsonl"
    path.write_text(_day([GOOD] * 3 + [bad] + [GOOD] * 4) + "\n")
    proc = khsim_here("calibrate", "ir", str(path), "--out", "p.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "too thin to fit" in proc.stderr and reason in proc.stderr, proc.stderr
    assert "sensor 2" not in proc.stderr  # only the bad sensor is named
    assert not (tmp_path / "p.toml").exists()


def test_the_shipped_days_are_not_thin() -> None:
    assert thin_data(load_calibration_data(), 5.0) == []


def test_bad_readings_files_are_clear_errors(tmp_path: Path) -> None:
    (tmp_path / "x.jsonl").write_text('{"day": 1, "sensor0": [1, 2]}\n')
    (tmp_path / "run.mcap").write_bytes(b"")
    for args, reason in [
        (["nope.jsonl"], "nope.jsonl: no such file"),
        (["x.jsonl"], "x.jsonl: not in the readings format"),
        (["run.mcap"], "a tap recording needs its sensor: K=run.mcap"),
        (["3=run.mcap", "x.jsonl"], "not both"),
        (["0=run.mcap"], "no recording for sensors 1, 2, 3, 4, 5, 6, 7"),
    ]:
        # the first in a real process (exit status 2, no traceback), the others in this one
        run = khsim if args == ["nope.jsonl"] else khsim_here
        proc = run("calibrate", "ir", *args, "--out", "p.toml", cwd=tmp_path)
        assert proc.returncode == 2 and reason in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------- profiles in scenarios


def _scenario(tmp_path: Path, default: str | None, robot1: str | None) -> Path:
    lines = [f'profile = "{default}"'] if default else []
    lines += ["[arena]", "width = 400", "height = 300"]
    lines += ["[[robot]]", "start = [45, 150, 180]", "[[robot]]", "start = [300, 150, 0]"]
    if robot1:
        lines.append(f'profile = "{robot1}"')
    path = tmp_path / "wall.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _profile(tmp_path: Path, name: str, **change: float) -> Path:
    cal = calibration()
    text = profile_to_toml(cal, name, ["test"])
    for field, delta in change.items():
        values = getattr(cal, field) + delta
        old = f"{field} = [" + ", ".join(repr(float(v)) for v in getattr(cal, field)) + "]"
        text = text.replace(old, f"{field} = [" + ", ".join(repr(float(v)) for v in values) + "]")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _readings(scenario, seconds: float = 1.0) -> np.ndarray:
    sim = Simulation(scenario, seed=3)
    out = []
    for _ in range(round(seconds / 0.02)):
        sim.step(0.02)
        out.append([r.proximity() for r in sim.robots])
    _readings.gain = sim._sensors.ir.gain.copy()
    sim.close()
    return np.array(out)


def test_a_profile_equal_to_the_built_in_fit_gives_the_same_readings(tmp_path: Path) -> None:
    """The per-robot path with the built-in parameters is the shared path, bit for bit
    (same machine, same run)."""
    _profile(tmp_path, "same")
    plain = _readings(load_scenario(_scenario(tmp_path, None, None)))
    same = _readings(load_scenario(_scenario(tmp_path, "same.toml", None)))
    assert np.array_equal(plain, same)


def test_a_robots_profile_changes_only_that_robots_readings(tmp_path: Path) -> None:
    _profile(tmp_path, "bright", floor=100.0)
    plain = _readings(load_scenario(_scenario(tmp_path, None, None)))
    scenario = load_scenario(_scenario(tmp_path, None, "bright.toml"))
    assert scenario.robot_profiles() == [None, "bright.toml"]
    mixed = _readings(scenario)
    assert np.array_equal(plain[:, 0], mixed[:, 0])  # robot 0: built-in
    rise = (mixed[:, 1] - plain[:, 1]).mean(axis=0)  # the floor's 100, times the gain
    np.testing.assert_allclose(rise, 100.0 * _readings.gain[1], atol=6.0)  # 50 samples


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda t: t.replace("noise_std = ", "noise_std = -"), "ir.noise_std: must be above 0"),
        (lambda t: t.replace("power = [", "power = [0.0, "), "ir.power: expected 8 numbers"),
        (lambda t: t.replace("format = 1", "format = 7"), "profile.format: expected 1"),
        (lambda t: t.replace("reach_mm = 100.0", "reach_mm = 80.0"), "ir.reach_mm: must be 100"),
        (lambda t: t.replace("[ir]", "[ir]\ncolour = 1"), "ir.colour: unknown key"),
        (lambda t: t.replace("floor = ", "#"), "ir.floor: missing"),
        (lambda t: t.replace("gain_spread = [", "gain_spread = [0.6, "), "ir.gain_spread"),
        (lambda t: t + "[[[", "TOML syntax error"),
    ],
)
def test_check_names_a_bad_profile_field(tmp_path: Path, edit, reason) -> None:
    path = _profile(tmp_path, "mine")
    path.write_text(edit(path.read_text()))
    scenario = _scenario(tmp_path, "mine.toml", None)
    with pytest.raises(ScenarioError, match=r"mine\.toml: ") as err:
        load_scenario(scenario)
    assert reason in str(err.value)
    proc = khsim_here("check", str(scenario), cwd=tmp_path)
    assert proc.returncode == 2 and reason in proc.stderr and "Traceback" not in proc.stderr


def test_a_profile_that_is_not_a_small_regular_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "big.toml").write_text("#" * 70_000)
    (tmp_path / "folder.toml").mkdir()
    for name, reason in [
        ("big.toml", "big.toml: file: 70000 bytes; a profile may have at most 65536 (64 KiB)"),
        ("folder.toml", "folder.toml: file: not a regular file (a directory)"),
    ]:
        with pytest.raises(ScenarioError) as err:
            load_scenario(_scenario(tmp_path, name, None))
        assert str(err.value).endswith(reason)


def test_check_names_a_missing_profile(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, None, "gone.toml")
    proc = khsim("check", str(scenario), cwd=tmp_path.parent)  # relative to the scenario
    assert proc.returncode == 2
    assert f"wall.toml: robot[1].profile: no such file: {tmp_path / 'gone.toml'}" in proc.stderr
    _profile(tmp_path, "gone")
    ok = khsim_here("check", str(scenario), cwd=tmp_path.parent)
    assert ok.returncode == 0 and ok.stdout.startswith(f"{scenario}: ok (")


def test_a_recording_holds_the_profile_and_replays_with_it(tmp_path: Path) -> None:
    from khsim.sim.scenario.profile import robot_calibrations
    from khsim.sinks.recording.reader import open_recording

    path = _profile(tmp_path, "bright", floor=100.0)
    scenario = _scenario(tmp_path, "bright.toml", None)
    proc = khsim("run", str(scenario), "--seconds", "0.5", "--record", "r.mcap", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rec = open_recording(tmp_path / "r.mcap")
    meta = json.loads(rec.run_info["robot_profiles"])
    sha = read_profile(path).sha256
    assert meta == [{"profile": "bright.toml", "name": "bright", "sha256": sha}] * 2
    path.unlink()  # replay and resimulation need only the recording
    cals = robot_calibrations(rec.scenario)
    assert all(np.array_equal(c.floor, calibration().floor + 100.0) for c in cals)
    recorded = [m.data["values"] for m in rec.messages(["/robots/proximity"])]
    assert np.mean(recorded) > 120  # the robots read with the profile's raised floor


def test_the_ir_rays_drawn_for_a_robot_follow_its_own_profile(tmp_path: Path) -> None:
    """/robots/ir_rays inverts each robot's own response: with a floor 100 higher, robot
    1's weak readings are nothing seen (full reach), where the built-in fit sees a wall."""
    import orjson

    from khsim.sim.scenario.profile import robot_calibrations
    from khsim.sim.sensors.ir import REACH_MM
    from khsim.sinks.recording import foxglove
    from khsim.sinks.recording.probe import SimProbe

    _profile(tmp_path, "bright", floor=100.0)
    scenario = load_scenario(_scenario(tmp_path, None, "bright.toml"))
    sim = Simulation(scenario, seed=3)
    got: dict[str, list] = {"/robots/proximity": [], "/robots/ir_rays": []}
    sink = lambda topic, m, t: topic in got and got[topic].append(orjson.loads(orjson.dumps(m)))  # noqa: E731
    SimProbe(sim, [sink]).attach()
    sim.step(0.5)
    sim.close()
    cals = robot_calibrations(scenario)
    by_time = {(p["timestamp"]["sec"], p["timestamp"]["nsec"]): p for p in got["/robots/proximity"]}
    assert len(got["/robots/ir_rays"]) >= 5
    for message in got["/robots/ir_rays"]:
        ts = message["entities"][0]["timestamp"]
        readings = by_time[(ts["sec"], ts["nsec"])]["values"]
        expect = foxglove.ir_ray_lengths_mm(readings, cals)
        for e, lengths in zip(message["entities"], expect, strict=True):
            pts = e["lines"][0]["points"]
            drawn = [
                1000 * math.hypot(b["x"] - a["x"], b["y"] - a["y"])
                for a, b in zip(pts[::2], pts[1::2], strict=True)
            ]
            np.testing.assert_allclose(drawn, lengths, atol=0.02)
    weak = [[int(f) + 60 for f in calibration().floor]]  # above the built-in floor only
    assert (foxglove.ir_ray_lengths_mm(weak) < REACH_MM).all()
    assert (foxglove.ir_ray_lengths_mm(weak, cals[1:]) == REACH_MM).all()


# ---------------------------------------------------------------- from tap recordings


def _facing_wall(k: int, d_mm: float, y_mm: float = 150.0) -> tuple[float, float, float]:
    """A pose that puts sensor k ``d_mm`` from the left wall (x = 0), looking at it."""
    heading = math.radians(180.0 - IR_DIRECTION_DEG[k])
    at = heading + math.radians(IR_POLAR_DEG[k])
    return d_mm - BODY_RADIUS_MM * math.cos(at), y_mm - BODY_RADIUS_MM * math.sin(at), heading


def test_calibrate_from_tap_recordings_of_an_emulated_robot(tmp_path: Path) -> None:
    """The documented procedure, with the emulator on real ptys as the robot: per sensor,
    one tap recording, the robot stepped 10 mm at a time from 10 mm, N polled 4 times at
    each station with a pause between stations. Sensor k is measured on robot k of one
    world (250 mm apart, out of each other's IR reach), the eight recordings made at once:
    the fit takes each sensor from its own recording, so the profile describes, sensor by
    sensor, the robot that sensor was measured on."""
    import contextlib

    from firmware_emu.server import Server
    from khsim.integration.tap import SerialTap
    from khsim.sinks.recording.writer import Recorder

    ys = [150.0 + 250.0 * k for k in range(8)]
    robots = [{"start": [200, y, 0]} for y in ys]
    world = {"arena": {"width": 400, "height": ys[-1] + 150.0}, "robot": robots}
    distances = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    entries = [f"{k}={tmp_path / f'sensor{k}.mcap'}" for k in range(8)]
    with (
        Server.from_scenario(world, seed=5, transport="pty", clock="realtime", baud=115200) as srv,
        contextlib.ExitStack() as stack,
    ):
        gain = np.array([srv.sim._sensors.ir.gain[k][k] for k in range(8)])  # sensor k, robot k
        clients = []
        for k in range(8):
            rec = stack.enter_context(
                Recorder(tmp_path / f"sensor{k}.mcap", None, clock_mode="tap", baud=115200)
            )
            tap = stack.enter_context(SerialTap(srv.ports[k], 115200, rec))
            clients.append(stack.enter_context(serial.Serial(tap.port, 115200, timeout=5)))
        for d in distances:
            for k in range(8):
                srv.teleport(k, *_facing_wall(k, d, ys[k]))
            time.sleep(0.03)  # a sensing tick at the new place
            for client in clients:
                for _ in range(4):
                    client.write(b"N\n")
                    assert client.readline().startswith(b"n,")
            time.sleep(0.3)  # the pause that ends a station (--gap-s 0.15)
    proc = khsim(
        "calibrate", "ir", *entries, "--out", "emu.toml", "--start-mm", "10", "--gap-s", "0.15",
        cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "your readings: 4 day(s), distances 10..60 mm" in proc.stdout
    readings = load_readings(entries, 10.0, 10.0, 0.15)
    assert readings.values.shape == (4, 8, 6)
    prof = read_profile(tmp_path / "emu.toml")
    # the profile describes the measured sensors: the built-in model times their gains,
    # within the reading noise (tolerance: 3 noise sigmas plus 5 % of the reading)
    truth = calibration().wall_reading(distances) * gain[:, None]
    fitted = prof.ir.wall_reading(distances)
    assert np.all(np.abs(fitted - truth) < 3 * calibration().noise_std + 0.05 * truth)


def test_a_sensor_measured_at_fewer_distances_is_fitted_on_those(tmp_path: Path) -> None:
    day = json.loads(DATA.read_text().splitlines()[0])
    day["sensor4"] = day["sensor4"][:6]  # 0..50 mm only
    (tmp_path / "short.jsonl").write_text(json.dumps(day) + "\n")
    proc = khsim_here("calibrate", "ir", "short.jsonl", "--out", "p.toml", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # no warnings either
    row = next(line.split() for line in proc.stdout.splitlines() if line.split()[:1] == ["4"])
    assert row[1] == "6" and float(row[2]) < 10.0
    cal = read_profile(tmp_path / "p.toml").ir
    np.testing.assert_array_less(
        np.abs(cal.wall_reading(np.arange(0, 51, 10.0))[4] - day["sensor4"]), 40
    )


def test_resimulation_reads_with_the_recorded_profile(tmp_path: Path) -> None:
    """A served run's N replies come from the profile; resimulating the recording (the
    profile file gone) answers them identically, the built-in model does not."""
    import dataclasses

    from firmware_emu.server import Server
    from khsim.integration.replay import resimulate
    from khsim.sinks.recording.reader import open_recording
    from khsim.sinks.recording.session import record_run

    _profile(tmp_path, "bright", floor=100.0, power=0.3)
    scenario = load_scenario(_scenario(tmp_path, "bright.toml", None))
    path = tmp_path / "served.mcap"
    server = Server.from_scenario(
        scenario, seed=2, transport="inproc", clock="virtual", baud=115200
    )
    try:
        with record_run(server.sim, path, seed=2, clock_mode="virtual", baud=115200, server=server):
            server.start()
            client = server.client(0)
            for k in range(12):
                client.write(b"D,2,2\n" if k == 0 else b"N\n")
                client.readline()
            server.stop()
    finally:
        server.close()
    (tmp_path / "bright.toml").unlink()
    rec = open_recording(path)
    same = resimulate(rec)["robots"][0]
    assert same["replies_identical"] == same["replies_compared"] == 12
    plain = dataclasses.replace(rec.scenario, profile=None, profiles=())
    other = resimulate(rec, plain)["robots"][0]
    assert other["replies_identical"] <= 1  # only the D reply: every N differs
