"""The sweep report's figures, with their spread: for the Table 8 grid of random clutter
maps (``clutter-<O>x<R>-s<seed>`` scenarios), path ratio and steps by obstacles × robots,
one line per method (algorithm, variant and any ``coordination``), 95 % intervals of the
mean per cell and per robot count, the paper's published steps marked. PNG, PDF and SVG.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

CLUTTER = re.compile(r"^clutter-(\d+)x(\d+)-s\d+$")
FORMATS = ("png", "pdf", "svg")


def method(row: dict[str, Any]) -> str:
    """A row's method label: ``algorithm/variant`` and its coordination if not the rules
    (a row without one ran the variant's default, ``planner.names.default_coordination``)."""
    from planner.names import Algorithm, default_coordination

    label = f"{row['algorithm']}/{row['variant']}"
    coord = row.get("coordination") or None
    if coord is None and row["algorithm"] != Algorithm.ORCA:
        coord = default_coordination(row["variant"])
    return f"{label}+{coord}" if coord not in (None, "rules") else label


def ci95(x: list[float]) -> float:
    """Half-width of the 95 % interval of the mean (Student t; 0 for n < 2)."""
    from scipy.stats import t

    n = len(x)
    if n < 2:
        return 0.0
    return float(t.ppf(0.975, n - 1) * np.std(x, ddof=1) / math.sqrt(n))


def grid_cells(rows: list[dict[str, Any]]) -> dict[tuple[str, int, int], list[dict[str, Any]]]:
    """Finished, error-free clutter rows by (method, obstacles, robots)."""
    out: dict[tuple[str, int, int], list[dict[str, Any]]] = {}
    for row in rows:
        m = CLUTTER.match(str(row.get("scenario", "")))
        if m is None or row.get("error") or row.get("steps") in (None, ""):
            continue
        key = (method(row), int(m.group(1)), int(m.group(2)))
        out.setdefault(key, []).append(row)
    return out


def make_figures(rows: list[dict[str, Any]], out: Path, published: dict) -> list[Path]:
    """Write the figures of ``rows`` to ``out``; ``published``: the paper's Table 8
    ``{(obstacles, robots): (turns, steps, ATTPD, AUTTD)}``. Returns the PNG paths."""
    cells = grid_cells(rows)
    if not cells:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = sorted({k[0] for k in cells})
    obstacles = sorted({k[1] for k in cells})
    made = []

    def save(fig: Any, name: str) -> None:
        from khsim.sweep.folder import replacing

        for ext in FORMATS:  # a new file renamed into place: never written through a link
            with replacing(out / f"{name}.{ext}", "wb") as fh:
                fig.savefig(fh, format=ext, dpi=150, bbox_inches="tight")
        plt.close(fig)
        made.append(out / f"{name}.png")

    fig, axes = plt.subplots(2, len(obstacles), figsize=(4.2 * len(obstacles), 7), squeeze=False)
    for col, o in enumerate(obstacles):
        for k, m in enumerate(methods):
            robots = sorted(r for (mm, oo, r) in cells if mm == m and oo == o)
            for row_ax, metric in ((0, "path_ratio"), (1, "steps")):
                vals = [[float(x[metric]) for x in cells[(m, o, r)]] for r in robots]
                x = np.array(robots) + 0.3 * (k - (len(methods) - 1) / 2)
                axes[row_ax, col].errorbar(
                    x,
                    [np.mean(v) for v in vals],
                    yerr=[ci95(v) for v in vals],
                    marker="o",
                    capsize=3,
                    label=m,
                )
        paper = sorted((r, v[1]) for (oo, r), v in published.items() if oo == o)
        if paper:
            axes[1, col].plot(*zip(*paper, strict=True), "kx", ms=8, label="paper (IPSO–IGSA)")
        axes[0, col].set_title(f"{o} obstacles")
        axes[0, col].axhline(1.05, color="grey", lw=0.8, ls="--")
        axes[1, col].set_xlabel("robots")
    axes[0, 0].set_ylabel("travelled / shortest (mean, 95 % CI)")
    axes[1, 0].set_ylabel("planning steps (mean, 95 % CI)")
    axes[1, -1].legend(fontsize=8)
    save(fig, "grid_ratio_steps")

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for m in methods:
        robots = sorted({r for (mm, _, r) in cells if mm == m})
        for ax, metric in zip(axes, ("path_ratio", "steps"), strict=True):
            vals = [
                [
                    float(x[metric])
                    for (mm, _, rr), xs in cells.items()
                    for x in xs
                    if mm == m and rr == r
                ]
                for r in robots
            ]
            mean = np.array([np.mean(v) for v in vals])
            half = np.array([ci95(v) for v in vals])
            ax.plot(robots, mean, marker="o", label=m)
            ax.fill_between(robots, mean - half, mean + half, alpha=0.2)
    paper = {}
    for (_, r), v in published.items():
        paper.setdefault(r, []).append(v[1])
    rs = sorted(paper)
    axes[1].plot(rs, [np.mean(paper[r]) for r in rs], "kx", ms=8, label="paper (IPSO–IGSA)")
    axes[0].set_ylabel("travelled / shortest")
    axes[1].set_ylabel("planning steps")
    for ax in axes:
        ax.set_xlabel("robots (all obstacle counts)")
    axes[1].legend(fontsize=8)
    save(fig, "by_robots")
    return made
