"""The CLI skeleton: subcommand discovery, error handling and exit codes."""

from __future__ import annotations

import subprocess
import sys

import pytest

from khsim.cli import build_parser, main


def test_every_command_module_is_registered() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert "bench" in sub.choices


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage: khsim" in capsys.readouterr().out


def test_console_entry_point_runs_as_module() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "khsim.cli", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0
    assert out.stdout.startswith("khsim ")
