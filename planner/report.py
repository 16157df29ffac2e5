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

ALGS = ("ipso-igsa", "ipso", "igsa")
VARIANTS = ("paper", "geodesic")

# The paper's numbers (its Tables 3-6 and 8; docs/planner.md cites the paper).
PAPER_T3 = {  # steps per robot 1-6, then all robots
    "ipso-igsa": [21, 21, 21, 11, 21, 11, 21],
    "ipso": [24, 25, 23, 14, 25, 13, 25],
    "igsa": [23, 31, 27, 13, 25, 15, 31],
}
PAPER_T4 = {  # average trajectory distance travelled (px), time (s), robots 1-6
    "ipso-igsa": (
        [329.665, 308.665, 291.006, 250.787, 293.626, 232.79],
        [15.234, 26.782, 45.362, 51.263, 58.234, 61.221],
    ),
    "ipso": (
        [359.267, 321.456, 308.665, 289.462, 267.556, 245.662],
        [17.432, 29.637, 48.538, 56.378, 62.469, 69.384],
    ),
    "igsa": (
        [387.873, 336.479, 321.483, 291.697, 272.463, 248.382],
        [24.347, 42.173, 52.467, 66.879, 78.467, 91.832],
    ),
}
PAPER_T5 = {  # actual (shortest), travelled, std (IPSO-IGSA)
    "shortest": [252.239, 274.590, 250, 130, 262.345, 221.655],
    "travelled": [329.665, 308.665, 291.006, 250.787, 293.626, 232.79],
    "std": [0, 10.5, 15.802, 28.979, 25.925, 33.065],
}
PAPER_T6 = {  # n robots: steps (3 algs), ATTPT (3), ATTPD (3)
    2: ((12, 16, 18), (15.19, 16.5, 18.4), (5.30, 6.7, 7.7)),
    3: ((15, 18, 20), (14.74, 18.6, 20.4), (7.26, 9.6, 10.6)),
    4: ((17, 21, 24), (16.75, 20.5, 22.6), (18.24, 20.3, 21.9)),
    5: ((19, 24, 26), (16.2, 21.6, 24.7), (19.72, 21.43, 23.89)),
    6: ((21, 27, 29), (17.02, 26.7, 28.2), (20.74, 23.2, 25.2)),
}
PAPER_T8 = {  # (obstacles, robots): IPSO-IGSA turns, steps, ATTPD, AUTTD
    (10, 5): (10, 19, 20.74, 36.89),
    (20, 5): (12, 19, 23.56, 42.24),
    (30, 5): (14, 21, 25.47, 51.56),
    (10, 10): (12, 25, 27.23, 86.12),
    (20, 10): (15, 27, 28.53, 102.67),
    (30, 10): (17, 27, 28.89, 120.23),
    (10, 15): (14, 29, 31.56, 198.45),
    (20, 15): (16, 29, 51.34, 234.34),
    (30, 15): (17, 29, 70.42, 286.78),
    (10, 20): (15, 31, 152.45, 458.76),
    (20, 20): (18, 31, 187.48, 552.56),
    (30, 20): (20, 31, 224.67, 640.34),
    (10, 25): (17, 39, 375.28, 1054.28),
    (20, 25): (20, 39, 439.29, 1244.78),
    (30, 25): (22, 39, 512.34, 1468.98),
}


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


def _group(rows, experiment):
    g = defaultdict(list)
    for r in rows:
        if r["experiment"] == experiment:
            g[(r["variant"], r["algorithm"])].append(r)
    return g


def attpd_of(runs) -> float:
    lengths = np.array([r["path_px"] for r in runs], dtype=float)
    shortest = np.array(runs[0]["shortest_px"], dtype=float)
    return float(np.abs(shortest - lengths.mean(axis=0)).sum())


def summarise(rows) -> dict:
    """``summary[variant][algorithm]`` on paper-table1 (the keys the issue names)."""
    g = _group(rows, "table1")
    out: dict = {}
    for v in VARIANTS:
        out[v] = {}
        for a in ALGS:
            runs = g.get((v, a), [])
            if not runs:
                continue
            out[v][a] = {
                "runs": len(runs),
                "success_rate": float(np.mean([r["success"] for r in runs])),
                "collisions": int(sum(r["collisions"] for r in runs)),
                "mean_steps": float(np.mean([r["steps"] for r in runs])),
                "std_steps": float(np.std([r["steps"] for r in runs])),
                "mean_path_ratio": float(np.mean([r["mean_path_ratio"] for r in runs])),
                "attpd": attpd_of(runs),
                "mean_turns": float(np.mean([r["mean_turns"] for r in runs])),
                "min_separation_px": float(min(r["min_separation_px"] for r in runs)),
                "mean_plan_seconds": float(np.mean([r["plan_seconds"] for r in runs])),
                "yields": int(sum(r["yields"] for r in runs)),
                "subgoals": int(sum(r["subgoals"] for r in runs)),
            }
    return out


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
    g = _group(rows, "table1")
    if not g:
        return []
    out = [
        "## Headline (paper-table1, 6 robots)",
        "",
        "| variant | algorithm | runs | success | collisions | steps | p(steps) | "
        "path / shortest | p(ratio) | ATTPD (px) | turns/robot | min gap (px) | plan s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        base = g.get((v, "ipso-igsa"), [])
        for a in ALGS:
            runs = g.get((v, a), [])
            if not runs:
                continue
            s = summary[v][a]
            steps = [r["steps"] for r in runs]
            ratio = [r["mean_path_ratio"] for r in runs]
            p1 = _pvalue([r["steps"] for r in base], steps) if a != "ipso-igsa" else math.nan
            p2 = (
                _pvalue([r["mean_path_ratio"] for r in base], ratio)
                if a != "ipso-igsa"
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
    for v in VARIANTS:
        s = summary.get(v, {})
        if not all(a in s for a in ALGS):
            continue
        m = [s[a]["mean_steps"] for a in ALGS]
        holds = m[0] <= m[1] <= m[2]
        out.append(
            f"- `{v}`: mean steps {m[0]:.2f} / {m[1]:.2f} / {m[2]:.2f} — the paper's ordering "
            f"IPSO–IGSA ≤ IPSO ≤ IGSA {'holds' if holds else 'does NOT hold'}."
        )
    return out + [""] if out else []


def _p(p: float) -> str:
    return "–" if not np.isfinite(p) else (f"{p:.3f}" if p >= 0.001 else "<0.001")


def _table3(rows) -> list[str]:
    g = _group(rows, "table1")
    if not g:
        return []
    out = ["## Table 3: steps to goal per robot (ours | paper)", ""]
    for v in VARIANTS:
        out += [
            f"`{v}`:",
            "",
            "| robot | " + " | ".join(f"{a} | paper" for a in ALGS) + " |",
            "|---|" + "---|---|" * len(ALGS),
        ]
        n = len(next(iter(g.values()))[0]["arrival_step"])
        for k in range(n + 1):
            cells = []
            for a in ALGS:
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
    g = _group(rows, "table1")
    if not g:
        return []
    out = [
        "## Table 4: average distance travelled (px) and arrival time (s, 1 s per step)",
        "",
    ]
    for v in VARIANTS:
        out += [
            f"`{v}`:",
            "",
            "| robot | " + " | ".join(f"{a} dist | paper | {a} time | paper" for a in ALGS) + " |",
            "|---|" + "---|---|---|---|" * len(ALGS),
        ]
        n = len(next(iter(g.values()))[0]["path_px"])
        for k in range(n):
            cells = []
            for a in ALGS:
                runs = g.get((v, a), [])
                d = [r["path_px"][k] for r in runs]
                t = [r["arrival_step"][k] for r in runs if r["arrival_step"][k] >= 0]
                pd, pt = PAPER_T4[a]
                cells.append(f"{_ms(d)} | {pd[k]} | {_ms(t)} | {pt[k]}")
            out.append(f"| {k + 1} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def _table5(rows) -> list[str]:
    g = _group(rows, "table1")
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
        + " | ".join(f"{v} travelled | ratio" for v in VARIANTS)
        + " | paper travelled ± std |",
        "|---|---|---|" + "---|---|" * len(VARIANTS) + "---|",
    ]
    for k in range(len(some["shortest_px"])):
        cells = []
        for v in VARIANTS:
            runs = g.get((v, "ipso-igsa"), [])
            d = np.array([r["path_px"][k] for r in runs])
            cells.append(f"{_ms(d)} | {_ms(d / some['shortest_px'][k])}")
        out.append(
            f"| {k + 1} | {some['shortest_px'][k]:.2f} [{some['shortest_lower_px'][k]:.2f}] | "
            f"{PAPER_T5['shortest'][k]} | "
            + " | ".join(cells)
            + f" | {PAPER_T5['travelled'][k]} ± {PAPER_T5['std'][k]} |"
        )
    return out + [""]


def _by_n(rows, experiment="robots"):
    g = defaultdict(list)
    for r in rows:
        if r["experiment"] == experiment:
            g[(r["n_robots"], r["variant"], r["algorithm"])].append(r)
    return g


def _table6(rows) -> list[str]:
    g = _by_n(rows)
    if not g:
        return []
    ns = sorted({k[0] for k in g})
    out = ["## Table 6 / Fig. 13: 1–10 robots on the paper map (ours | paper)", ""]
    for v in VARIANTS:
        out += [
            f"`{v}`:",
            "",
            "| robots | "
            + " | ".join(f"steps {a}" for a in ALGS)
            + " | "
            + " | ".join(f"ATTPT {a}" for a in ALGS)
            + " | "
            + " | ".join(f"ATTPD {a}" for a in ALGS)
            + " | success |",
            "|---|" + "---|" * (3 * len(ALGS) + 1),
        ]
        for n in ns:
            paper = PAPER_T6.get(n)
            st, at, ad, succ = [], [], [], []
            for ai, a in enumerate(ALGS):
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
        if r["experiment"] == "clutter":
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


# ----------------------------------------------------------------- figures
def make_figures(rows, out_dir: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []

    def save(fig, name):
        for ext in ("png", "pdf"):
            fig.savefig(os.path.join(out_dir, f"{name}.{ext}"), dpi=120, bbox_inches="tight")
        plt.close(fig)
        made.append(os.path.join(out_dir, f"{name}.png"))

    g = _by_n(rows)
    if g:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, VARIANTS, strict=True):
            for a in ALGS:
                ns = sorted({k[0] for k in g if k[1] == v and k[2] == a})
                ax.plot(ns, [attpd_of(g[(n, v, a)]) for n in ns], marker="o", label=a)
            ax.set_title(f"ATTPD vs robots ({v})")
            ax.set_xlabel("robots")
            ax.legend()
        axes[0].set_ylabel("ATTPD (px)")
        save(fig, "fig13_attpd_vs_robots")
    t1 = _group(rows, "table1")
    if t1:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, VARIANTS, strict=True):
            for a in ALGS:
                runs = t1.get((v, a), [])
                if not runs:
                    continue
                width = max(len(r["uttd_px"]) for r in runs)
                mat = np.array(
                    [r["uttd_px"] + [r["uttd_px"][-1]] * (width - len(r["uttd_px"])) for r in runs]
                )
                ax.plot(np.arange(width), mat.mean(axis=0), label=a)
            ax.set_title(f"UTTD per step ({v})")
            ax.set_xlabel("step")
            ax.legend()
        axes[0].set_ylabel("Σ_k |g_k − c_k| (px)")
        save(fig, "fig14_uttd_per_step")
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, VARIANTS, strict=True):
            width = 0.27
            for i, a in enumerate(ALGS):
                runs = t1.get((v, a), [])
                if not runs:
                    continue
                turns = np.array([r["turns"] for r in runs]).mean(axis=0)
                ax.bar(np.arange(len(turns)) + 1 + (i - 1) * width, turns, width, label=a)
            ax.set_title(f"turns per robot ({v})")
            ax.set_xlabel("robot")
            ax.legend()
        axes[0].set_ylabel("turns (> 5°)")
        save(fig, "fig15_turns")
    return made
