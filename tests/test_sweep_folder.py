"""The sweep's output folder against a careless or hostile user (issue 19): someone
else's ``report.md`` and ``summary.json`` are kept unless ``--overwrite``, no file is
written through a planted symbolic link, and a tampered ``manifest.jsonl`` or
``sweep.json`` is one clear line naming the file (and the line), never a traceback;
the folder stays usable."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from khsim.cli import main

TINY = 'name = "tiny"\nscenarios = ["empty"]\n[grid]\nparticles = [5]\niterations = [2]\n'
OUTPUTS = ("results.csv", "results.parquet", "summary.json", "report.md")


def _sweep(tmp: Path, out: Path, *extra: str) -> int:
    return main(["sweep", str(tmp / "tiny.toml"), "--out", str(out), "--jobs", "1", *extra])


@pytest.fixture(scope="module")
def done(tmp_path_factory) -> Path:
    """A finished one-run sweep's folder (copied by each test that changes it)."""
    tmp = tmp_path_factory.mktemp("tiny")
    (tmp / "tiny.toml").write_text(TINY)
    assert _sweep(tmp, tmp / "done", "--no-progress") == 0
    return tmp / "done"


def _copy(done: Path, tmp_path: Path) -> Path:
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "out"
    shutil.copytree(done, out)
    return out


def _error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("khsim: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("name", ["report.md", "summary.json"])
def test_someone_elses_report_is_kept_unless_overwrite(tmp_path, capsys, name) -> None:
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "theirs"
    out.mkdir()
    (out / name).write_text("my own notes\n")
    assert _sweep(tmp_path, out) == 2
    err = _error(capsys)
    assert f"holds {name} but no sweep.json: not a khsim sweep folder" in err
    assert "--overwrite" in err
    assert (out / name).read_text() == "my own notes\n"
    assert sorted(p.name for p in out.iterdir()) == [name]  # nothing written, no .lock
    assert _sweep(tmp_path, out, "--overwrite", "--no-progress") == 0
    assert (out / name).read_text() != "my own notes\n" and (out / "sweep.json").is_file()


@pytest.mark.parametrize("name", [*OUTPUTS, "sweep.json", "manifest.jsonl", ".lock"])
def test_no_file_is_written_through_a_planted_link(done, tmp_path, capsys, name) -> None:
    out = _copy(done, tmp_path)
    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    (out / name).unlink()
    (out / name).symlink_to(outside)
    assert _sweep(tmp_path, out) == 2
    assert f"{out / name} is a symbolic link: a sweep writes no file through a link" in _error(
        capsys
    )
    assert outside.read_text() == "precious\n"
    dangling = tmp_path / "nowhere.txt"
    (out / name).unlink()
    (out / name).symlink_to(dangling)
    assert _sweep(tmp_path, out) == 2
    _error(capsys)
    assert not dangling.exists()


def test_a_link_planted_while_a_table_is_written_is_replaced_not_followed(tmp_path) -> None:
    from khsim.sweep.folder import replacing

    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    link = tmp_path / "report.md"
    link.symlink_to(outside)
    for guess in ("report.md.tmp", ".report.md.tmp"):  # the old fixed temporary names
        (tmp_path / guess).symlink_to(outside)
    with replacing(link) as fh:
        fh.write("# a report\n")
    assert outside.read_text() == "precious\n"
    assert not link.is_symlink() and link.read_text() == "# a report\n"
    with pytest.raises(RuntimeError), replacing(tmp_path / "x.md") as fh:
        fh.write("half")
        raise RuntimeError
    assert not (tmp_path / "x.md").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")) == [
        ".report.md.tmp",
        "report.md.tmp",
    ]  # no temporary file left behind


def _line(done: Path) -> dict:
    return json.loads((done / "manifest.jsonl").read_text().splitlines()[0])


def _tampered(done: Path) -> list[tuple[str, bytes, str]]:
    """(what, manifest bytes, what the error says): the seven tracebacks of issue 19."""
    good = _line(done)
    row_list = {**good, "row": list(good["row"].values())}
    seed_text = {**good, "row": {**good["row"], "seed": "abc"}}
    steps_text = {**good, "row": {**good["row"], "steps": "many"}}
    long_name = {**good, "row": {**good["row"], "coordination": "x" * 65}}
    no_key = {k: v for k, v in good.items() if k != "key"}
    no_row = {k: v for k, v in good.items() if k != "row"}
    deep = "[" * 100_000 + "]" * 100_000

    def dumps(obj) -> bytes:
        return (json.dumps(obj) + "\n").encode()

    return [
        ("bad JSON", b'{"key": "a", "row": }\n', "line 1: not a manifest entry: not JSON"),
        ("a list", b"[1, 2]\n", "line 1: not a manifest entry: expected a JSON object, got list"),
        ("no key", dumps(no_key), "line 1: not a manifest entry: key: expected a key"),
        ("no row", dumps(no_row), "line 1: not a manifest entry: row: expected an object"),
        ("row a list", dumps(row_list), "row: expected an object, got ["),
        ("seed text", dumps(seed_text), 'row.seed: expected a seed, got "abc"'),  # ArrowInvalid
        ("steps text", dumps(steps_text), 'row.steps: expected a count or null, got "many"'),
        ("not UTF-8", dumps(good) + b'{"key": "\xff\xfe"}\n', "line 2: not UTF-8 text"),
        ("deep", (deep + "\n").encode(), "line 1: not a manifest entry: nested too deep"),
        ("extra", dumps({**good, "extra": {"path_px": "x"}}), "extra.path_px: expected a list"),
        (
            "long name",
            dumps(long_name),
            'row.coordination: expected a grid value (a number, true/false, numbers or a name), got "xxxx',
        ),
    ]


@pytest.mark.parametrize("case", range(11))
def test_a_tampered_manifest_is_one_line_naming_file_and_line(done, tmp_path, capsys, case):
    what, data, message = _tampered(done)[case]
    out = _copy(done, tmp_path)
    (out / "manifest.jsonl").write_bytes(data)
    assert _sweep(tmp_path, out) == 2, what
    err = _error(capsys)
    assert f"{out / 'manifest.jsonl'}: line " in err and message in err, (what, err)


def test_a_directory_for_the_manifest_or_state_is_a_clear_error(done, tmp_path, capsys) -> None:
    out = _copy(done, tmp_path)
    (out / "manifest.jsonl").unlink()
    (out / "manifest.jsonl").mkdir()
    assert _sweep(tmp_path, out) == 2
    assert f"{out / 'manifest.jsonl'} is a directory, not a file a sweep can write" in _error(
        capsys
    )
    os.rmdir(out / "manifest.jsonl")
    (out / "sweep.json").unlink()
    (out / "sweep.json").mkdir()
    assert _sweep(tmp_path, out) == 2
    assert f"{out / 'sweep.json'} is a directory" in _error(capsys)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"[" * 100_000 + b"]" * 100_000, "not a khsim sweep state file (nested too deep)"),
        (b'["fingerprint"]', "not a khsim sweep state file (no fingerprint)"),
        (b'{"fingerprint": 7}', "not a khsim sweep state file (no fingerprint)"),
        (b'{"fingerprint": "x", "identity": [1]}', "holds results of a different sweep"),
        (b'{"fingerprint": "\xff"}', "not a khsim sweep state file ("),
    ],
)
def test_a_tampered_state_file_is_a_clear_error(done, tmp_path, capsys, data, message) -> None:
    out = _copy(done, tmp_path)
    (out / "sweep.json").write_bytes(data)
    assert _sweep(tmp_path, out) == 2
    err = _error(capsys)
    assert str(out) in err and message in err


def test_after_a_refusal_the_folder_still_resumes(done, tmp_path, capsys) -> None:
    """A refused manifest is left as it was: mend the line and the same command runs."""
    out = _copy(done, tmp_path)
    good = (out / "manifest.jsonl").read_bytes()
    (out / "manifest.jsonl").write_bytes(good + b'{"key": 3}\n')
    assert _sweep(tmp_path, out) == 2
    assert "line 2: not a manifest entry: key: expected a key, got 3" in _error(capsys)
    assert (out / "manifest.jsonl").read_bytes() == good + b'{"key": 3}\n'
    (out / "manifest.jsonl").write_bytes(good)
    assert _sweep(tmp_path, out, "--no-progress") == 0
    assert "1 of 1 runs finished (0 now" in capsys.readouterr().out


def test_a_recording_path_planted_as_a_link_is_the_runs_error(tmp_path) -> None:
    """``hil`` with ``record = true``: the worker replaces a lost attempt's file, but never
    writes through a link planted at a run's (predictable) recording path."""
    from khsim.sweep.grid import expand
    from khsim.sweep.results import read_csv
    from khsim.sweep.spec import load_sweep

    (tmp_path / "tiny.toml").write_text(
        'mode = "hil"\nscenarios = ["empty"]\nrecord = true\n[grid]\nmax_steps = [1]\n'
    )
    out = tmp_path / "out"
    (run,) = expand(load_sweep(tmp_path / "tiny.toml"), out)
    mcap = Path(run.payload["record"]["mcap"])
    mcap.parent.mkdir(parents=True)
    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    mcap.symlink_to(outside)
    assert _sweep(tmp_path, out, "--no-progress") == 0  # the run's error is its row
    (row,) = read_csv(out / "results.csv")
    assert (
        row["error"] == f"ValueError: {mcap} is a symbolic link: a sweep writes no file through it"
    )
    assert outside.read_text() == "precious\n"


def test_a_sweep_over_named_choices_resumes(tmp_path, capsys) -> None:
    # a [grid] of names (coordination, reserve_order) was refused on resume: the manifest
    # check took every grid value for a number
    spec = 'name = "choices"\nscenarios = ["empty"]\n[grid]\ncoordination = ["reserve"]\n'
    spec += 'reserve_order = ["shortest"]\n'
    (tmp_path / "tiny.toml").write_text(spec)
    out = tmp_path / "out"
    assert _sweep(tmp_path, out, "--no-progress") == 0
    first = (out / "results.csv").read_text()
    assert "reserve,shortest" in first
    assert _sweep(tmp_path, out, "--no-progress") == 0  # nothing to run, nothing refused
    assert (out / "results.csv").read_text() == first
