"""``khsim paper``'s figures (PNG and PDF): Fig. 13 (ATTPD against the number of robots),
Fig. 14 (UTTD per step) and Fig. 15 (turns per robot)."""

from __future__ import annotations

import os

import numpy as np

from planner.names import PAPER_ALGORITHMS, Experiment, Variant
from planner.paper.summary import attpd_of, by_config, by_robot_count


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

    g = by_robot_count(rows)
    if g:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, Variant, strict=True):
            for a in PAPER_ALGORITHMS:
                ns = sorted({k[0] for k in g if k[1] == v and k[2] == a})
                ax.plot(ns, [attpd_of(g[(n, v, a)]) for n in ns], marker="o", label=a)
            ax.set_title(f"ATTPD vs robots ({v})")
            ax.set_xlabel("robots")
            ax.legend()
        axes[0].set_ylabel("ATTPD (px)")
        save(fig, "fig13_attpd_vs_robots")
    t1 = by_config(rows, Experiment.TABLE1)
    if t1:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, Variant, strict=True):
            for a in PAPER_ALGORITHMS:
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
        for ax, v in zip(axes, Variant, strict=True):
            width = 0.27
            for i, a in enumerate(PAPER_ALGORITHMS):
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
