"""Hostile input to every subcommand: one ``khsim: error:`` line (or argparse's usage
error), a non-zero exit, no traceback, and no half-made files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from khsim.cli import main

KHSIM = [sys.executable, "-m", "khsim.cli"]


def fails(capsys: pytest.CaptureFixture[str], argv: list[str], expect: str) -> str:
    """Run ``khsim argv``; assert a clean failure whose stderr contains ``expect``."""
    try:
        rc = main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        rc = exit_.code
    err = capsys.readouterr().err
    assert rc not in (0, None), err
    assert "Traceback" not in err
    assert expect in err, err
    return err


# Argument values refused before any world is built or any file is made.
@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["run", "--seed", "-5"], "a seed must be >= 0"),
        (["run", "--video", "x.mp4", "--video-fps", "0"], "--video-fps: must be a positive"),
        (["run", "--video", "x.mp4", "--video-fps", "1e9"], "at most 240"),
        (["run", "--video", "x.mp4", "--video-speed", "-1"], "--video-speed: must be a positive"),
        (["serve", "empty", "--seed", "-1"], "a seed must be >= 0"),
        (["serve", "empty", "--window-ms", "-5"], "--window-ms: must be >= 0"),
        (["serve", "empty", "--baud", "7"], "baud rate 7 is outside 300..4000000"),
        (["serve", "empty", "--independent-clients"], "apply to the virtual clock only"),
        (["drive", "--scenario", "empty", "--timeout", "-1"], "--timeout: must be a positive"),
        (["drive", "--scenario", "empty", "--max-steps", "0"], "--max-steps: must be a positive"),
        (["tap", "--device", "/dev/ptmx", "--seconds", "-1"], "--seconds: must be a positive"),
        (["tap", "--device", "/dev/ptmx", "--baud", "7"], "baud rate 7 is outside"),
        (["tap", "--device", "/dev/ptmx", "--baud", "0"], "--baud 0 (unlimited)"),
        (["replay", "x.mcap", "--fps", "nan"], "expected a finite number"),
        (["replay", "x.mcap", "--stills-count", "-1"], "--stills-count: must be a positive"),
        (["replay", "x.mcap", "--preset", "bogus"], "invalid choice: 'bogus'"),
        (["replay", "x.mcap", "--start", "-5"], "--start: must be >= 0"),
        (["demo", "--stills", "0"], "--stills: must be a positive"),
        (["demo", "--video-speed", "0"], "--video-speed: must be a positive"),
        (["demo", "--seed", "-1"], "a seed must be >= 0"),
        (["demo", "--baud", "7"], "baud rate 7 is outside"),
        (["demo", "--video-size", "99999x1"], "--video-size 99999x1: must be between"),
        (["bench", "sim", "--robots", "0"], "--robots: must be a positive"),
        (["bench", "sim", "--seconds", "-1"], "--seconds: must be a positive"),
        (["bench", "serial", "--exchanges", "0"], "--exchanges: must be a positive"),
        (["bench", "serial", "--seconds", "0"], "--seconds: must be a positive"),
        (["bench", "render", "--frames", "0"], "--frames: must be a positive"),
        (["bench", "render", "--pairs", "0"], "--pairs: must be a positive"),
        (["check", "clutter-1000000x5"], "at most 2000 obstacles"),
        (["run", "foraging", "--until-delivered", "0"], "--until-delivered: must be a positive"),
        (["run", "foraging", "--until-delivered", "2"], "--until-delivered needs --controller"),
    ],
)
def test_bad_values_are_refused(
    capsys: pytest.CaptureFixture[str], argv: list[str], expect: str
) -> None:
    fails(capsys, argv, expect)


@pytest.mark.parametrize(
    ("scenario", "count", "expect"),
    [("foraging", "11", "11 objects to deliver, but foraging has 10"), ("empty", "1", "has 0")],
)
def test_until_delivered_beyond_the_tables_objects_is_refused_before_the_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, scenario: str, count: str, expect: str
) -> None:
    out = tmp_path / "run.mcap"
    argv = ["run", scenario, "--controller", "forage", "--until-delivered", count]
    fails(capsys, [*argv, "--fast", "--record", str(out)], expect)
    assert not out.exists()


def test_run_with_no_robots_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    fails(capsys, ["run", "clutter-0x0", "--seconds", "0.1"], "has no robots")


def test_bad_video_makes_no_recording(capsys, tmp_path: Path) -> None:
    rec = tmp_path / "r.mcap"
    fails(
        capsys, ["run", "--record", str(rec), "--video", str(tmp_path / "r.avi")], "unknown video"
    )
    fails(capsys, ["run", "--record", str(rec), "--video", str(rec)], "unknown video type")
    same = tmp_path / "same.mp4"
    fails(capsys, ["run", "--record", str(same), "--video", str(same)], "name the same file")
    assert not rec.exists() and not same.exists()
    err = fails(capsys, ["run", "--video", "v.mp4", "--video-size", "abc"], "--video-size 'abc'")
    assert "--size" not in err.replace("--video-size", "")


def test_demo_out_that_is_a_file(capsys, tmp_path: Path) -> None:
    out = tmp_path / "file"
    out.write_text("keep me")
    fails(capsys, ["demo", "--fast", "--out", str(out)], "exists and is not a folder")
    assert out.read_text() == "keep me"


def test_tap_link_problems_make_no_recording(capsys, tmp_path: Path) -> None:
    rec = tmp_path / "t.mcap"
    base = ["tap", "--device", "/dev/ptmx", "--seconds", "0.1", "--record", str(rec)]
    fails(capsys, [*base, "--link", str(tmp_path / "missing" / "k")], "no folder")
    (tmp_path / "file").write_text("")
    fails(capsys, [*base, "--link", str(tmp_path / "file")], "exists and is not a symlink")
    assert not rec.exists()


def test_a_second_server_cannot_take_a_running_servers_link(tmp_path: Path) -> None:
    from firmware_emu.transports import TransportError
    from firmware_emu.transports.pty import PtyTransport

    link = str(tmp_path / "khepera0")
    first = PtyTransport(link=link)
    try:
        with pytest.raises(TransportError, match="another running server holds it"):
            PtyTransport(link=link)
        assert os.readlink(link) == first.port  # untouched by the refused second one
    finally:
        first.close()
    second = PtyTransport(link=link)  # free again once the first is closed
    try:
        assert os.readlink(link) == second.port
    finally:
        second.close()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    assert main(["run", "--seconds", "3", "--record", str(path)]) == 0
    return path


def test_damaged_recordings_give_one_line(capsys, recording: Path, tmp_path: Path) -> None:
    data = recording.read_bytes()
    zeroed = bytearray(data)
    zeroed[len(data) // 3 : len(data) // 3 + 64] = bytes(64)  # inside the chunk, footer kept
    bad = tmp_path / "zeroed.mcap"
    bad.write_bytes(bytes(zeroed))
    fails(capsys, ["replay", str(bad)], "damaged MCAP data")
    video = tmp_path / "v.mp4"
    fails(capsys, ["replay", str(bad), "--no-progress", "--video", str(video)], "damaged")
    assert not video.exists()  # no half-written video left behind
    fails(capsys, ["replay", str(tmp_path)], "is a directory")


def test_stills_into_a_file_or_too_many(capsys, recording: Path, tmp_path: Path) -> None:
    fails(capsys, ["replay", str(recording), "--stills", str(recording)], "not a folder")
    fails(capsys, ["replay", str(recording), "--stills", str(tmp_path / "s"), "--stills-count",
                   "5000"], "--stills-count: must be at most 1000")  # fmt: skip
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())


def test_closed_stdout_is_not_a_traceback() -> None:
    r, w = os.pipe()
    os.close(r)
    try:
        out = subprocess.run([*KHSIM, "scenarios"], stdout=w, stderr=subprocess.PIPE, text=True)
    finally:
        os.close(w)
    assert out.returncode == 141
    assert "Traceback" not in out.stderr


@pytest.mark.slow
def test_sigterm_during_replay_video_leaves_a_playable_file(
    recording: Path, tmp_path: Path
) -> None:
    import av

    video = tmp_path / "v.mp4"
    proc = subprocess.Popen(
        [*KHSIM, "replay", str(recording), "--video", str(video), "--no-progress",
         "--fps", "240", "--size", "3840x2160"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 30
    while not video.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (0, 130), err  # finished first, or interrupted cleanly
    assert "Traceback" not in err
    with av.open(str(video)) as container:
        frames = sum(1 for _ in container.decode(video=0))
    assert frames >= 1


# Numbers that overflowed a conversion or ran until killed (issue 11, item 7).
@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["run", "empty", "--seconds", "1e308"], "--seconds: must be at most 86400 s"),
        (["run", "empty", "--seconds", "1e20"], "--seconds: must be at most 86400 s"),
        (["serve", "empty", "--speedup", "1e308"], "--speedup: must be at most 1000"),
        (["serve", "empty", "--speedup", "0"], "--speedup: must be a positive number"),
        (["serve", "empty", "--tcp", "70000"], "--tcp: must be at most 65535"),
        (["serve", "empty", "--window-ms", "1e300"], "--window-ms: must be at most 10000 ms"),
        (["drive", "--scenario", "empty", "--step-mm", "1e308"], "--step-mm: must be at most"),
        (["drive", "--scenario", "empty", "--max-steps", "9" * 30], "--max-steps: must be at"),
        (["drive", "--scenario", "empty", "--timeout", "1e9"], "--timeout: must be at most"),
        (["tap", "--device", "/dev/ptmx", "--seconds", "1e20"], "--seconds: must be at most"),
        (["replay", "x.mcap", "--speed", "1e-300"], "--speed: must be at least 0.01"),
        (["replay", "x.mcap", "--end", "1e300"], "--end: must be at most"),
        (["paper", "--runs", "0"], "--runs: must be a positive integer"),
        (["paper", "--jobs", "100000"], "--jobs: must be at most 256"),
        (["bench", "planner", "--baseline-steps", "0"], "--baseline-steps: must be a positive"),
        (["bench", "sim", "--robots", "1000000"], "--robots: must be at most"),
        (["run", "--seed", "1" + "0" * 5000], "--seed: expected an integer"),
    ],
)
def test_numbers_out_of_their_range_are_refused(
    capsys: pytest.CaptureFixture[str], argv: list[str], expect: str
) -> None:
    fails(capsys, argv, expect)


def _numeric_options(parser, prog=""):
    """(command, option, action) for every option of every (nested) subcommand."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _numeric_options(sub, f"{prog} {name}".strip())
        elif action.option_strings and action.type is not None:
            yield prog, action.option_strings[-1], action


def test_every_numeric_option_is_bounded_and_its_range_documented() -> None:
    from khsim.base.argtypes import Bounded
    from khsim.cli import build_parser

    seen = 0
    for prog, option, action in _numeric_options(build_parser()):
        if action.type in (str,) or getattr(action.type, "__module__", "") == "pathlib":
            continue
        if getattr(action.type, "bounded", None):  # an address: checks its port range itself
            continue
        assert isinstance(action.type, Bounded), f"khsim {prog} {option}: unbounded number"
        assert action.type.hi < float("inf")
        assert "%(type)s" in (action.help or ""), f"khsim {prog} {option}: range not in --help"
        seen += 1
    assert seen >= 40  # run, serve, drive, tap, replay, demo, paper, bench ...


def test_replay_of_a_device_or_fifo_says_what_it_is(capsys, tmp_path: Path) -> None:
    fails(capsys, ["replay", "/dev/zero"], "/dev/zero: not a regular file (a character device)")
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)  # opening it for reading would block until a writer came
    fails(capsys, ["replay", str(fifo)], f"{fifo}: not a regular file (a FIFO)")
    fails(capsys, ["replay", str(tmp_path / "gone.mcap")], "gone.mcap: no such recording")


def _first_chunk(data: bytes) -> int:
    import struct

    offset = 8  # after the magic
    while data[offset] != 0x06:  # opcode of a chunk record
        offset += 9 + struct.unpack_from("<Q", data, offset + 1)[0]
    return offset


def test_a_damaged_chunk_length_gives_a_reason(capsys, recording: Path, tmp_path: Path) -> None:
    import struct

    data = bytearray(recording.read_bytes())
    chunk = _first_chunk(bytes(data))
    # the chunk's records length (after 3 times, a size, a CRC and "zstd")
    struct.pack_into("<Q", data, chunk + 45, 2**62)
    bad = tmp_path / "long.mcap"
    bad.write_bytes(bytes(data))
    err = fails(capsys, ["replay", str(bad)], "damaged MCAP data (")
    assert "damaged MCAP data ()" not in err
    assert "claims more bytes than the file holds" in err
