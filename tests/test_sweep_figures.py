"""The sweep report's figures and spread: 95 % intervals, method labels, the files."""

from __future__ import annotations

import numpy as np
import pytest

from khsim.sweep.figures import ci95, grid_cells, make_figures, method
from khsim.sweep.report import render_markdown


def _rows() -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for coord in ("rules", "reserve"):
        for o in (10, 20):
            for r in (5, 10):
                for s in range(4):
                    rows.append(
                        {
                            "scenario": f"clutter-{o}x{r}-s{s}",
                            "algorithm": "ipso-igsa",
                            "variant": "geodesic",
                            "coordination": coord,
                            "steps": int(20 + r + rng.integers(0, 5)),
                            "path_ratio": float(1.0 + rng.random() / 10),
                            "error": "",
                        }
                    )
    return rows


def test_ci95_is_the_student_t_half_width() -> None:
    x = [1.0, 2.0, 3.0, 4.0]
    assert ci95(x) == pytest.approx(3.182446 * np.std(x, ddof=1) / 2.0, rel=1e-5)
    assert ci95([1.0]) == 0.0


def test_methods_are_told_apart_by_coordination() -> None:
    cells = grid_cells(_rows())
    assert {k[0] for k in cells} == {"ipso-igsa/geodesic", "ipso-igsa/geodesic+reserve"}
    assert all(len(v) == 4 for v in cells.values())
    assert method({"algorithm": "orca", "variant": "geodesic"}) == "orca/geodesic"
    # a row without a coordination ran its variant's default
    assert method({"algorithm": "ipso", "variant": "geodesic"}) == "ipso/geodesic+spacetime"
    assert method({"algorithm": "ipso", "variant": "paper", "coordination": ""}) == "ipso/paper"


@pytest.mark.slow
def test_figures_are_written_as_png_pdf_and_svg(tmp_path) -> None:
    made = make_figures(_rows(), tmp_path, {(10, 5): (10, 19, 0, 0), (20, 10): (15, 27, 0, 0)})
    assert [p.name for p in made] == ["grid_ratio_steps.png", "by_robots.png"]
    for p in made:
        for ext in ("png", "pdf", "svg"):
            assert p.with_suffix(f".{ext}").stat().st_size > 1000
    assert make_figures([{"scenario": "paper-table1", "steps": 3}], tmp_path / "x", {}) == []


def test_report_gives_n_intervals_and_figures() -> None:
    cell = {
        "scenario": "clutter-10x5-s{seed}",
        "algorithm": "ipso-igsa",
        "variant": "geodesic",
        "params": {},
        "runs": 4,
        "finished": 4,
        "errors": 0,
        "n": 4,
        "success_rate": 1.0,
        "collisions": 0,
        "mean_steps": 20.0,
        "std_steps": 1.0,
        "ci95_steps": 1.5,
        "p_steps": None,
        "mean_path_ratio": 1.04,
        "std_path_ratio": 0.01,
        "ci95_path_ratio": 0.02,
        "max_path_ratio": 1.06,
        "p_path_ratio": None,
        "attpd": 1.0,
        "mean_auttd": 2.0,
        "mean_turns": 3.0,
        "mean_plan_seconds": 0.1,
    }
    from pathlib import Path

    text = render_markdown(
        "t", [cell], {"finished": 4, "runs": 4, "errors": 0}, [], "", [Path("grid_ratio_steps.png")]
    )
    assert "| 4/4 | 0 | 100 % | 4 | 0 | 20.00 ± 1.00 | 18.50–21.50 |" in text
    assert "1.020–1.060 | 1.060 |" in text
    assert "![grid_ratio_steps](grid_ratio_steps.png)" in text
