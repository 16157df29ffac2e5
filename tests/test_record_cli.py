"""The command line: ``run --record --video`` and ``replay`` (summary, --json, errors)."""

from __future__ import annotations

import json
from pathlib import Path

import av
import pytest

from khsim.cli import main


def test_run_records_and_films_then_replay_summarises(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, video = tmp_path / "run.mcap", tmp_path / "run.mp4"
    assert (
        main(
            [
                "run",
                "--seconds",
                "1",
                "--seed",
                "5",
                "--record",
                str(rec),
                "--video",
                str(video),
                "--video-size",
                "320x240",
                "--video-fps",
                "10",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert f"recording: {rec}" in out and "video:" in out
    with av.open(str(video)) as c:
        assert sum(1 for _ in c.decode(video=0)) == 11
    assert main(["replay", str(rec), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scenario"] == "paper-table1" and summary["seed"] == 5
    assert summary["duration_s"] == 1.0 and summary["sim_steps"] == 100 and summary["complete"]
    assert main(["replay", str(rec)]) == 0
    assert "paper-table1" in capsys.readouterr().out


def test_replay_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main(["replay", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err
