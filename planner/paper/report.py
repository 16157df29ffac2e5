"""``khsim paper``'s outputs from the result rows: summary.json, report.md, figures.

Our numbers sit beside the paper's (Das et al. 2016, restated in
``docs/planner.md``); means are ± one standard deviation over seeds; differences
between algorithms are tested with the two-sided Mann–Whitney U test (scipy), which
assumes nothing about the distribution of steps or path ratios.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict

import numpy as np

from planner.names import PAPER_ALGORITHMS, Algorithm, Experiment, Variant
from planner.paper.figures import make_figures
from planner.paper.published import PAPER_T3, PAPER_T4, PAPER_T5, PAPER_T6, PAPER_T8
from planner.paper.summary import attpd_of, by_config, by_robot_count, summarise


def _ms(x) -> str:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return "–"
    return f"{a.mean():.2f} ± {a.std():.2f}" if a.size > 1 else f"{a.mean():.2f}"


def _pvalue(a, b) -> float:
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or len(b) < 2 or (np.all(a == a[0]) and np.all(b == a[0])):
        return math.nan
    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


def write_all(rows, out_dir: str, command: str = "") -> dict:
    """Write summary.json, report.md and the figures; returns the summary."""
    summary = summarise(rows)
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2, sort_keys=True)
    figures = make_figures(rows, out_dir)
    with open(os.path.join(out_dir, "report.md"), "w") as fh:
        fh.write(render_markdown(rows, summary, figures, command))
    return summary


# ----------------------------------------------------------------- markdown
def render_markdown(rows, summary, figures, command: str = "") -> str:
    lines = ["# khsim paper: IPSO–IGSA multi-robot planning, reproduced", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [
        "Robots are the paper's size (r = 6 px = 35 mm, a Khepera II) and move at most one",
        "body diameter (12 px = 70 mm) per planning step; all lengths are in paper pixels.",
        "`paper` = the published fitness (straight-line goal term); `geodesic` = the goal term",
        "replaced by the exact shortest collision-free distance (visibility graph).",
        "Mean ± std over seeds; p = two-sided Mann–Whitney U against IPSO–IGSA.",
        "",
    ]
    lines += _headline(rows, summary)
    lines += _table3(rows)
    lines += _table4(rows)
    lines += _table5(rows)
    lines += _table6(rows)
    lines += _table8(rows)
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{os.path.basename(f)}]({os.path.basename(f)})" for f in figures]
        lines += [""]
    return "\n".join(lines) + "\n"


def _headline(rows, summary) -> list[str]:
    g = by_config(rows, Experiment.TABLE1)
    if not g:
        return []
    out = [
        "## Headline (paper-table1, 6 robots)",
        "",
        "| variant | algorithm | runs | success | collisions | steps | p(steps) | "
        "path / shortest | p(ratio) | ATTPD (px) | turns/robot | min gap (px) | plan s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in Variant:
        base = g.get((v, Algorithm.IPSO_IGSA), [])
        for a in PAPER_ALGORITHMS:
            runs = g.get((v, a), [])
            if not runs:
                continue
            s = summary[v][a]
            steps = [r["steps"] for r in runs]
            ratio = [r["mean_path_ratio"] for r in runs]
            p1 = (
                _pvalue([r["steps"] for r in base], steps) if a != Algorithm.IPSO_IGSA else math.nan
            )
            p2 = (
                _pvalue([r["mean_path_ratio"] for r in base], ratio)
                if a != Algorithm.IPSO_IGSA
                else math.nan
            )
            out.append(
                f"| {v} | {a} | {len(runs)} | {100 * s['success_rate']:.0f} % | "
                f"{s['collisions']} | {_ms(steps)} | {_p(p1)} | {_ms(ratio)} | {_p(p2)} | "
                f"{s['attpd']:.2f} | {s['mean_turns']:.2f} | {s['min_separation_px']:.2f} | "
                f"{s['mean_plan_seconds']:.2f} |"
            )
    out += ["", "Paper (all robots): steps 21 / 25 / 31 (IPSO–IGSA / IPSO / IGSA).", ""]
    out += _ordering(summary)
    return out


def _ordering(summary) -> list[str]:
    out = []
    for v in Variant:
        s = summary.get(v, {})
        if not all(a in s for a in PAPER_ALGORITHMS):
            continue
        m = [s[a]["mean_steps"] for a in PAPER_ALGORITHMS]
        holds = m[0] <= m[1] <= m[2]
        out.append(
            f"- `{v}`: mean steps {m[0]:.2f} / {m[1]:.2f} / {m[2]:.2f} — the paper's ordering "
            f"IPSO–IGSA ≤ IPSO ≤ IGSA {'holds' if holds else 'does NOT hold'}."
        )
    return out + [""] if out else []


def _p(p: float) -> str:
    return "–" if not np.isfinite(p) else (f"{p:.3f}" if p >= 0.001 else "<0.001")


def _table3(rows) -> list[str]:
    g = by_config(rows, Experiment.TABLE1)
    if not g:
        return []
    out = ["## Table 3: steps to goal per robot (ours | paper)", ""]
    for v in Variant:
        out += [
            f"`{v}`:",
            "",
            "| robot | " + " | ".join(f"{a} | paper" for a in PAPER_ALGORITHMS) + " |",
            "|---|" + "---|---|" * len(PAPER_ALGORITHMS),
        ]
        n = len(next(iter(g.values()))[0]["arrival_step"])
        for k in range(n + 1):
            cells = []
            for a in PAPER_ALGORITHMS:
                runs = g.get((v, a), [])
                if k < n:
                    vals = [r["arrival_step"][k] for r in runs if r["arrival_step"][k] >= 0]
                else:
                    vals = [r["steps"] for r in runs]
                paper = PAPER_T3[a][k] if k < 6 else PAPER_T3[a][6]
                cells.append(f"{_ms(vals)} | {paper}")
            label = str(k + 1) if k < n else "all"
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def _table4(rows) -> list[str]:
    g = by_config(rows, Experiment.TABLE1)
    if not g:
        return []
    out = [
        "## Table 4: average distance travelled (px) and arrival time (s, 1 s per step)",
        "",
    ]
    for v in Variant:
        out += [
            f"`{v}`:",
            "",
            "| robot | "
            + " | ".join(f"{a} dist | paper | {a} time | paper" for a in PAPER_ALGORITHMS)
            + " |",
            "|---|" + "---|---|---|---|" * len(PAPER_ALGORITHMS),
        ]
        n = len(next(iter(g.values()))[0]["path_px"])
        for k in range(n):
            cells = []
            for a in PAPER_ALGORITHMS:
                runs = g.get((v, a), [])
                d = [r["path_px"][k] for r in runs]
                t = [r["arrival_step"][k] for r in runs if r["arrival_step"][k] >= 0]
                pd, pt = PAPER_T4[a]
                cells.append(f"{_ms(d)} | {pd[k]} | {_ms(t)} | {pt[k]}")
            out.append(f"| {k + 1} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def _table5(rows) -> list[str]:
    g = by_config(rows, Experiment.TABLE1)
    if not g:
        return []
    some = next(iter(g.values()))[0]
    out = [
        "## Table 5: exact shortest path vs travelled (IPSO–IGSA)",
        "",
        "Shortest = visibility graph on the obstacles grown by r (circumscribed 8-per-quadrant",
        "offset: an upper bound; the inscribed one gives the lower bound in brackets).",
        "",
        "| robot | shortest (ours) | paper 'actual' | "
        + " | ".join(f"{v} travelled | ratio" for v in Variant)
        + " | paper travelled ± std |",
        "|---|---|---|" + "---|---|" * len(Variant) + "---|",
    ]
    for k in range(len(some["shortest_px"])):
        cells = []
        for v in Variant:
            runs = g.get((v, Algorithm.IPSO_IGSA), [])
            d = np.array([r["path_px"][k] for r in runs])
            cells.append(f"{_ms(d)} | {_ms(d / some['shortest_px'][k])}")
        out.append(
            f"| {k + 1} | {some['shortest_px'][k]:.2f} [{some['shortest_lower_px'][k]:.2f}] | "
            f"{PAPER_T5['shortest'][k]} | "
            + " | ".join(cells)
            + f" | {PAPER_T5['travelled'][k]} ± {PAPER_T5['std'][k]} |"
        )
    return out + [""]


def _table6(rows) -> list[str]:
    g = by_robot_count(rows)
    if not g:
        return []
    ns = sorted({k[0] for k in g})
    out = ["## Table 6 / Fig. 13: 1–10 robots on the paper map (ours | paper)", ""]
    for v in Variant:
        out += [
            f"`{v}`:",
            "",
            "| robots | "
            + " | ".join(f"steps {a}" for a in PAPER_ALGORITHMS)
            + " | "
            + " | ".join(f"ATTPT {a}" for a in PAPER_ALGORITHMS)
            + " | "
            + " | ".join(f"ATTPD {a}" for a in PAPER_ALGORITHMS)
            + " | success |",
            "|---|" + "---|" * (3 * len(PAPER_ALGORITHMS) + 1),
        ]
        for n in ns:
            paper = PAPER_T6.get(n)
            st, at, ad, succ = [], [], [], []
            for ai, a in enumerate(PAPER_ALGORITHMS):
                runs = g.get((n, v, a), [])
                if not runs:
                    st.append("–"), at.append("–"), ad.append("–")
                    continue
                pp = (
                    (f" \\| {paper[0][ai]}", f" \\| {paper[1][ai]}", f" \\| {paper[2][ai]}")
                    if paper
                    else ("", "", "")
                )
                lengths = np.array([r["path_px"] for r in runs])
                st.append(_ms([r["steps"] for r in runs]) + pp[0])
                at.append(f"{lengths.mean():.2f}" + pp[1])
                ad.append(f"{attpd_of(runs):.2f}" + pp[2])
                succ.append(np.mean([r["success"] for r in runs]))
            out.append(
                f"| {n} | "
                + " | ".join(st)
                + " | "
                + " | ".join(at)
                + " | "
                + " | ".join(ad)
                + f" | {100 * np.mean(succ):.0f} % |"
            )
        out.append("")
    out += [
        "ATTPT here = mean over robots of each robot's mean travelled length (px); the paper's",
        "ATTPT column (15–28) has no stated unit, so only its trend compares.",
        "",
    ]
    return out


def _table8(rows) -> list[str]:
    g = defaultdict(list)
    for r in rows:
        if r["experiment"] == Experiment.CLUTTER:
            g[(r["n_obstacles"], r["n_robots"], r["variant"])].append(r)
    if not g:
        return []
    out = [
        "## Table 8: random clutter, IPSO–IGSA (ours | paper)",
        "",
        "| obstacles | robots | variant | runs | success | collisions | turns/robot | steps | "
        "ATTPD (px) | AUTTD (px) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for o, n, v in sorted(g):
        runs = g[(o, n, v)]
        p = PAPER_T8.get((o, n), ("–",) * 4)
        # ATTPD per run layout differs (each seed is its own map): mean per-run deviation.
        dev = [
            float(np.abs(np.array(r["path_px"]) - np.array(r["shortest_px"])).sum()) for r in runs
        ]
        out.append(
            f"| {o} | {n} | {v} | {len(runs)} | {100 * np.mean([r['success'] for r in runs]):.0f} % | "
            f"{sum(r['collisions'] for r in runs)} | {_ms([r['mean_turns'] for r in runs])} \\| {p[0]} | "
            f"{_ms([r['steps'] for r in runs])} \\| {p[1]} | {_ms(dev)} \\| {p[2]} | "
            f"{_ms([r['auttd_px'] for r in runs])} \\| {p[3]} |"
        )
    out += [
        "",
        "Each seed is a different random map (khsim.clutter), so ATTPD is taken per run",
        "(Σ_k |travelled_k − shortest_k|) and then averaged. Turns are per robot here; the",
        "paper's Table 8 turns column is probably per run (no unit given).",
        "",
    ]
    return out
