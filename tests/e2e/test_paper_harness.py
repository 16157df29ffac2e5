"""``khsim paper`` on a tiny set: files, summary keys, resume, clear errors."""

from __future__ import annotations

import csv
import json

from khsim.cli import main


def test_quick_table1_writes_everything_and_resumes(tmp_path, capsys) -> None:
    out = tmp_path / "p"
    args = ["paper", "--quick", "--experiments", "table1", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"paper", "geodesic"}
    for variant in ("paper", "geodesic"):
        assert set(summary[variant]) == {"ipso-igsa", "ipso", "igsa"}
        for s in summary[variant].values():
            for key in (
                "success_rate",
                "collisions",
                "mean_steps",
                "mean_path_ratio",
                "attpd",
                "mean_turns",
            ):
                assert key in s
            assert s["collisions"] == 0 and s["success_rate"] == 1.0
            assert s["mean_path_ratio"] >= 1.0 - 1e-9
    assert summary["geodesic"]["ipso-igsa"]["mean_path_ratio"] <= 1.10
    report = (out / "report.md").read_text()
    assert "Table 3" in report and "21 / 25 / 31" in report and "Table 5" in report
    # ours and the paper's values in columns of their own, with units and n; no step count
    # beside a time; a caution under p-values from few runs; variants named for what they are
    assert "\\|" not in report and "ours | paper" not in report
    assert "| ipso-igsa (steps) | paper ipso-igsa (steps) |" in report
    assert "| paper ipso-igsa (s) |" in report and "ipso-igsa time" not in report
    assert "(n 1)" in report and "Caution: these p-values come from as few as 1 run " in report
    assert "| geodesic fitness (shortest-path goal term) | ipso-igsa | 1 |" in report
    assert "`paper`:" not in report and "`geodesic`:" not in report
    for name in ("fig14_uttd_per_step", "fig15_turns"):
        assert (out / f"{name}.png").stat().st_size > 1000
        assert (out / f"{name}.pdf").stat().st_size > 1000
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    # A rerun finds every run already done and runs nothing new.
    capsys.readouterr()
    assert main(args) == 0
    assert "6 of 6 runs already" in capsys.readouterr().err
    with open(out / "results.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 6


def test_bad_arguments_are_clear_errors(tmp_path, capsys) -> None:
    assert main(["paper", "--experiments", "table9", "--out", str(tmp_path)]) == 2
    assert "unknown experiment(s): table9" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "results.csv").write_text("not,a,results\nfile,at,all\n")
    assert main(["paper", "--quick", "--out", str(bad), "--no-progress"]) == 2
    assert "not a results file" in capsys.readouterr().err
