"""``khsim sweep`` end to end: the local pool, a Dask LocalCluster and a real ``dask
scheduler`` with two ``dask worker`` processes (one killed with SIGKILL mid-sweep) give the
same table; resume, Ctrl-C, failing runs, lost workers, hardware-in-the-loop runs with
recordings; the rows are ``khsim paper``'s."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from khsim.cli import main
from khsim.sweep.results import CLOCK_COLUMNS, columns, read_csv

KHSIM = [sys.executable, "-m", "khsim.cli"]
GRID = """name = "t"
scenarios = ["empty", "nogoal.toml"]
algorithms = ["ipso-igsa", "ipso"]
variants = ["paper"]  # its default coordination, the rules, lets the optimiser choose moves
seeds = [0, 1]
[grid]
particles = [10]
iterations = [5, 20]
"""
NOGOAL = "[arena]\nwidth = 600\nheight = 400\n[[robot]]\nstart = [100, 100, 0]\n"
TWO = """name = "two"
[arena]
width = 600
height = 400
[[robot]]
start = [100, 100, 0]
goal = [400, 100]
[[robot]]
start = [100, 300, 0]
goal = [400, 300]
"""
TOTAL = 16  # 2 scenarios x 2 algorithms x 2 iteration counts x 2 seeds
FAILING = "ValueError: the scenario has no robot with a goal"


def _sweep(argv: list[str]) -> tuple[int, list[dict]]:
    """``khsim sweep ARGV --json`` in this process: exit status and JSON events."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["sweep", *argv, "--json"])
    return rc, [json.loads(line) for line in out.getvalue().splitlines()]


def _table(folder: Path) -> list[dict]:
    """results.csv without the wall-clock columns (what every backend must agree on)."""
    rows = read_csv(folder / "results.csv")
    return [{k: v for k, v in r.items() if k not in CLOCK_COLUMNS} for r in rows]


def _manifest_keys(folder: Path) -> list[str]:
    lines = (folder / "manifest.jsonl").read_text().splitlines()
    return [json.loads(line)["key"] for line in lines]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sweep-files")
    (d / "grid.toml").write_text(GRID)
    (d / "nogoal.toml").write_text(NOGOAL)
    (d / "two.toml").write_text(TWO)
    return d


@pytest.fixture(scope="module")
def local(files, tmp_path_factory) -> tuple[Path, list[dict]]:
    """The grid on the local process pool (2 workers): output folder and events."""
    out = tmp_path_factory.mktemp("local") / "out"
    rc, events = _sweep([str(files / "grid.toml"), "--out", str(out), "--jobs", "2"])
    assert rc == 0
    return out, events


def test_local_pool_writes_one_row_per_run_and_failing_runs_are_rows(local) -> None:
    import pyarrow.parquet as pq

    out, events = local
    assert events[0] == {
        "event": "start",
        "total": TOTAL,
        "finished": 0,
        "todo": TOTAL,
        "backend": "local process pool, 2 workers",
    }
    assert [e["event"] for e in events[1:]] == ["run"] * TOTAL + ["end"]
    assert events[-1]["executed"] == TOTAL and events[-1]["errors"] == TOTAL // 2
    rows = read_csv(out / "results.csv")
    assert list(rows[0]) == columns(("particles", "iterations"))
    assert len(rows) == TOTAL and len({tuple(r.values()) for r in _table(out)}) == TOTAL
    planned = [r for r in rows if r["scenario"] == "empty"]
    failed = [r for r in rows if r["scenario"] == "nogoal.toml"]
    assert all(r["error"] == "" and r["success"] == "True" for r in planned)
    assert all(int(r["steps"]) > 10 and float(r["path_ratio"]) >= 1.0 for r in planned)
    assert all(r["collisions"] == "0" and float(r["attpd"]) > 0 for r in planned)
    assert len({r["steps"] for r in planned}) > 1  # seeds and parameters matter
    assert all(r["error"] == FAILING and r["success"] == "False" for r in failed)
    assert all(r["steps"] == "" for r in failed)
    assert len({r["worker"] for r in rows}) == 2  # both workers ran
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["seed"] for r in table] == [int(r["seed"]) for r in rows]
    assert [r["steps"] for r in table] == [int(r["steps"]) if r["steps"] else None for r in rows]
    assert [r["path_ratio"] for r in table[:8]] == [float(r["path_ratio"]) for r in rows[:8]]
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["runs"], summary["finished"], summary["errors"]) == (16, 16, 8)
    cells = summary["cells"]
    assert len(cells) == 8 and cells[0]["params"] == {"particles": 10, "iterations": 5}
    assert cells[0]["runs"] == 2 and cells[0]["success_rate"] == 1.0
    assert cells[0]["mean_steps"] == sum(int(r["steps"]) for r in rows[:2]) / 2
    assert cells[-1]["errors"] == 2 and cells[-1]["mean_steps"] is None
    report = (out / "report.md").read_text()
    assert "| empty | ipso | paper | 10 | 5 | 2/2 | 0 | 100 % |" in report
    assert "## Runs with an error (8)" in report and FAILING in report


def test_second_run_executes_nothing_and_changes_nothing(local, files) -> None:
    out, _ = local
    before = {n: (out / n).read_bytes() for n in ("results.csv", "manifest.jsonl")}
    rc, events = _sweep([str(files / "grid.toml"), "--out", str(out), "--jobs", "2"])
    assert rc == 0
    assert events[0]["todo"] == 0 and events[0]["finished"] == TOTAL
    assert [e["event"] for e in events] == ["start", "end"] and events[-1]["executed"] == 0
    assert {n: (out / n).read_bytes() for n in before} == before


def test_local_cluster_gives_the_same_table(local, files, tmp_path) -> None:
    out, _ = local
    rc, events = _sweep([str(files / "grid.toml"), "--out", str(tmp_path), "--cluster", "local:2"])
    assert rc == 0 and events[0]["backend"] == "Dask LocalCluster, 2 workers"
    assert _table(tmp_path) == _table(out)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _processes():
    """Processes started in the block; stopped last first (workers before their scheduler,
    which lets them close at once), killed if they linger."""
    started: list[subprocess.Popen] = []
    try:
        yield started
    finally:
        for p in reversed(started):
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_dask_scheduler_two_workers_one_killed_every_row_once(local, files, tmp_path) -> None:
    out, _ = local
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    with _processes() as procs:  # all at once: the workers and the sweep wait for the scheduler
        scheduler = [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port)]
        procs.append(subprocess.Popen([*scheduler, "--no-dashboard"], **quiet))
        for name in ("w1", "w2"):
            worker = [*dask, "worker", address, "--nthreads", "1", "--no-nanny", "--name", name]
            worker += ["--no-dashboard", "--preload", "khsim.sweep.adapter"]  # imports early
            procs.append(subprocess.Popen(worker, **quiet))
        sweep = subprocess.Popen(
            [*KHSIM, "sweep", str(files / "grid.toml"), "--out", str(tmp_path), "--json"]
            + ["--cluster", address, "--connect-timeout", "120"],
            stdout=subprocess.PIPE,
            text=True,
        )
        procs.append(sweep)
        pids = {procs[1].pid, procs[2].pid}
        killed, done_at_kill, lines = None, None, []
        for line in sweep.stdout:
            lines.append(json.loads(line))
            ev = lines[-1]
            if ev["event"] == "run" and killed is None:
                pid = int(ev["worker"].rsplit(":", 1)[1])
                assert pid in pids
                os.kill(pid, signal.SIGKILL)  # it has already taken its next run
                killed, done_at_kill = pid, ev["done"]
        assert sweep.wait(60) == 0
    assert done_at_kill < TOTAL
    runs = [e for e in lines if e["event"] == "run"]
    assert len(runs) == TOTAL and len({e["key"] for e in runs}) == TOTAL
    later = {int(e["worker"].rsplit(":", 1)[1]) for e in runs[done_at_kill:]}
    assert pids - {killed} <= later  # the survivor took over
    keys = _manifest_keys(tmp_path)
    assert len(keys) == TOTAL and len(set(keys)) == TOTAL
    assert _table(tmp_path) == _table(out)


def test_scheduler_not_there_is_a_clear_error(files, tmp_path, capsys) -> None:
    port = _free_port()
    argv = [str(files / "grid.toml"), "--out", str(tmp_path / "o"), "--connect-timeout", "1"]
    rc = main(["sweep", *argv, "--cluster", f"tcp://127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("khsim: error: cannot reach the Dask scheduler at tcp://")
    assert "Traceback" not in err


def test_ctrl_c_keeps_finished_rows_and_the_rerun_completes(local, files, tmp_path) -> None:
    out, _ = local
    sweep = subprocess.Popen(
        [*KHSIM, "sweep", str(files / "grid.toml"), "--out", str(tmp_path), "--jobs", "2"]
        + ["--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        runs = 0
        for line in sweep.stdout:
            if json.loads(line)["event"] == "run":
                runs += 1
                if runs == 2:
                    os.killpg(sweep.pid, signal.SIGINT)  # as a terminal's Ctrl-C does
                    break
        rest = sweep.stdout.read()
        assert sweep.wait(60) == 130
    finally:
        if sweep.poll() is None:
            sweep.kill()
    end = json.loads(rest.splitlines()[-1])
    assert end["event"] == "end" and end["status"] == "interrupted"
    assert "interrupted; rerun the same command to resume" in sweep.stderr.read()
    kept = _manifest_keys(tmp_path)
    assert 2 <= len(kept) < TOTAL and len(read_csv(tmp_path / "results.csv")) == len(kept)
    rc, events = _sweep([str(files / "grid.toml"), "--out", str(tmp_path), "--jobs", "1"])
    assert rc == 0 and events[0]["todo"] == TOTAL - len(kept)
    keys = _manifest_keys(tmp_path)
    assert len(keys) == TOTAL and len(set(keys)) == TOTAL
    assert _table(tmp_path) == _table(out)


def test_changed_sweep_is_refused_and_new_reuses_shared_runs(local, files, tmp_path, capsys):
    out, _ = local
    shutil.copytree(out, tmp_path / "out")
    changed = files / "grid3.toml"
    changed.write_text(GRID.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))
    argv = [str(changed), "--out", str(tmp_path / "out"), "--jobs", "1"]
    assert main(["sweep", *argv]) == 2
    assert (
        "holds results of a different sweep (changed: seeds); pass --new" in capsys.readouterr().err
    )
    rc, events = _sweep([*argv, "--new"])
    assert rc == 0 and events[0]["todo"] == TOTAL // 2  # only seed 2's runs
    rows = _table(tmp_path / "out")
    assert [r for r in rows if r["seed"] != "2"] == _table(out)
    assert len(rows) == TOTAL * 3 // 2


def test_a_worker_killed_mid_run_is_retried_or_reported_lost(files) -> None:
    from khsim.parallel.pool import ProcessPool
    from khsim.sweep import task
    from khsim.sweep.grid import expand
    from khsim.sweep.spec import load_sweep

    spec = files / "long.toml"
    spec.write_text(
        'scenarios = ["paper-table1"]\nvariants = ["paper"]\n'
        "[grid]\nparticles = [10, 100]\niterations = [5, 250]\n"
    )
    runs = expand(load_sweep(spec))
    # ~0.1 s and ~4 s of planning: the long run is still going when the short one ends
    short, long = runs[0].payload, runs[-1].payload
    retried: list[tuple] = []
    killed: list[int] = []
    with ProcessPool(2, task.warm) as pool:
        for retries in (0, 1):
            seen = []
            gen = pool.run(task.execute, [short, long], retries, lambda *a: retried.append(a))
            for outcome in gen:
                seen.append(outcome)
                if len(seen) == 1:
                    assert outcome.index == 0
                    mine = int(outcome.value["worker"].rsplit(":", 1)[1])
                    killed.append(next(p for p in pool.pids if p != mine))
                    os.kill(killed[-1], signal.SIGKILL)
            assert [o.index for o in seen] == [0, 1]
            if retries == 0:
                assert seen[1].lost and "died (1 attempts)" in seen[1].lost
                assert seen[1].value is None and retried == []
            else:
                assert retried and retried[0][:2] == (1, 1)
                assert seen[1].attempts == 2 and seen[1].value["metrics"]["steps"] > 0
        assert pool.pids and not set(killed) & set(pool.pids)


def test_hil_sweep_records_each_run_and_matches_khsim_run(files, tmp_path) -> None:
    from khsim.sinks.recording.reader import open_recording

    spec = files / "hil.toml"
    spec.write_text('mode = "hil"\nscenarios = ["two.toml"]\nseeds = [3]\nrecord = true\n')
    rc, events = _sweep([str(spec), "--out", str(tmp_path / "o"), "--jobs", "1"])
    assert rc == 0
    (row,) = read_csv(tmp_path / "o" / "results.csv")
    assert row["error"] == "" and row["success"] == "True"
    (mcap,) = (tmp_path / "o" / "recordings").glob("*.mcap")
    assert mcap.name.startswith("two-ipso-igsa-geodesic-s3-")
    rec = open_recording(mcap)
    summary = rec.summary()
    assert summary["complete"] and summary["seed"] == 3
    assert summary["metrics"]["summary"]["steps"] == int(row["steps"])
    key = next(e["key"] for e in events if e["event"] == "run")
    assert rec.run_info["sweep.run_key"] == key
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(
            ["run", str(files / "two.toml"), "--planner", "ipso-igsa", "--fast"]
            + [
                "--seed",
                "3",
                "--json",
            ]
        )
    assert rc == 0
    ref = json.loads(out.getvalue().splitlines()[-1])
    assert ref["steps"] == int(row["steps"]) and ref["success"]
    assert ref["true_robot_contacts"] + ref["true_obstacle_contacts"] == int(row["collisions"])


def test_sweep_rows_are_khsim_paper_rows(tmp_path) -> None:
    """Planning-only sweep runs are ``khsim paper``'s runs, number for number."""
    from planner.paper import experiments as ex

    cases = [
        ("geodesic", 1, None, ex.Job("table1", "geodesic", "ipso-igsa", 1)),
        ("paper", 0, 7, ex.Job("robots", "paper", "ipso-igsa", 0, n_robots=7)),
    ]
    for variant, seed, robots, job in cases:
        text = f'scenarios = ["paper-table1"]\nvariants = ["{variant}"]\nseeds = [{seed}]\n'
        if robots:
            text += f"[grid]\nrobots = [{robots}]\n"
        else:  # khsim paper runs every variant with the rules
            text += '[grid]\ncoordination = ["rules"]\n'
        spec = tmp_path / f"{variant}.toml"
        spec.write_text(text)
        assert _sweep([str(spec), "--out", str(tmp_path / variant), "--jobs", "1"])[0] == 0
        (row,) = read_csv(tmp_path / variant / "results.csv")
        extra = json.loads((tmp_path / variant / "manifest.jsonl").read_text())["extra"]
        ref = ex.run_job(job)
        assert (int(row["steps"]), int(row["success"] == "True")) == (ref["steps"], ref["success"])
        assert int(row["collisions"]) == ref["collisions"]
        assert float(row["path_ratio"]) == ref["mean_path_ratio"]
        assert float(row["turns"]) == ref["mean_turns"]
        assert float(row["auttd"]) == ref["auttd_px"]
        assert extra["path_px"] == json.loads(ref["path_px"])
        assert extra["shortest_px"] == json.loads(ref["shortest_px"])


def test_without_pyarrow_or_dask_the_csv_is_written_and_errors_are_clear(
    files, tmp_path, monkeypatch
):
    spec = files / "fail.toml"
    spec.write_text('scenarios = ["nogoal.toml"]\n')
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc, events = _sweep([str(spec), "--out", str(tmp_path), "--jobs", "1"])
    assert rc == 0 and "pyarrow is not installed, so no results.parquet" in err.getvalue()
    assert not (tmp_path / "results.parquet").exists()
    (row,) = read_csv(tmp_path / "results.csv")
    assert row["error"] == FAILING
    # A failed run is finished; --retry-errors runs it again (and it fails the same way).
    assert _sweep([str(spec), "--out", str(tmp_path), "--jobs", "1"])[1][0]["todo"] == 0
    rc, events = _sweep([str(spec), "--out", str(tmp_path), "--jobs", "1", "--retry-errors"])
    assert events[0]["todo"] == 1 and len(read_csv(tmp_path / "results.csv")) == 1
    monkeypatch.setitem(sys.modules, "distributed", None)  # Dask not installed
    with contextlib.redirect_stderr(err):
        assert main(["sweep", str(spec), "--out", str(tmp_path / "d"), "--cluster", "local"]) == 2
    assert "--cluster needs Dask, which is not installed: pip install" in err.getvalue()
    assert not (tmp_path / "d").exists()


def test_a_lost_run_is_a_row_that_the_next_invocation_runs_again(files) -> None:
    from khsim.parallel.outcome import Outcome
    from khsim.sweep.engine import _finished, entry_of
    from khsim.sweep.grid import expand
    from khsim.sweep.spec import load_sweep

    run = expand(load_sweep(files / "grid.toml"))[0]
    entry = entry_of(run, Outcome(0, lost="worker process pid 7 died (4 attempts)", attempts=4))
    assert entry["final"] is False and entry["attempts"] == 4
    assert entry["row"]["error"] == "lost: worker process pid 7 died (4 attempts)"
    assert entry["row"]["success"] is False and entry["row"]["steps"] is None
    assert not _finished(entry, retry_errors=False)
    done = entry_of(run, Outcome(0, value={"metrics": {"steps": 3, "success": True}}))
    assert done["final"] and _finished(done, retry_errors=False)
