"""Table I rows and the before/after plot of docs/results.md, from exp1 run folders.

Run: ``python docs/results/table1.py`` prints the rows; ``--plot PNG`` draws the plot.
Folders: ``/tmp/acc/exp1-<setup>-<plant>-s<seed>`` (first round),
``/tmp/acc3/exp1-<tag>-<plant>-s<seed>`` (second round), ``/tmp/g4/exp1-eq-<plant>-s<seed>`` and
``/tmp/g4/rest-<plant>-s<seed>`` (third round: one scale per unit in the equilibrium target;
images at rest), each with its attempts.csv.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

METHODS = ("nnkm", "lnkm", "mbkm", "ssm", "pcc")
SEEDS = (0, 5, 7)
ROWS = (("/tmp/acc/exp1-paper", "paper", (0,)),
        ("/tmp/acc/exp1-default", "default, paper data, f43281f", (0, 2)),
        ("/tmp/acc3/exp1-cur", "default, paper data", (0, 2)),
        ("/tmp/acc3/exp1-3x", "default, paper3x data", (0, 2)),
        ("/tmp/g4/exp1-eq", "paper3x data, one scale per unit, images while moving", (0, 2)),
        ("/tmp/g4/rest", "paper3x data, one scale per unit, images at rest", (2,)))
PLOT = (("/tmp/acc/exp1-paper", 0, "paper setup, k=0"),
        ("/tmp/acc/exp1-default", 0, "default setup, paper data (f43281f), k=0"),
        ("/tmp/acc3/exp1-3x", 0, "default setup, paper3x data, k=0"),
        ("/tmp/g4/exp1-eq", 0, "one scale per unit, k=0"),
        ("/tmp/g4/rest", 2, "one scale per unit, images at rest, k=2"))


def errors(folder: str, k: int) -> dict[str, np.ndarray] | None:
    """Each method's final errors (mm) at imaging budget k, or None without a run."""
    path = Path(folder) / "attempts.csv"
    if not path.exists():
        return None
    out: dict[str, list[float]] = {}
    with path.open() as f:
        for r in csv.DictReader(f):
            if int(r["imaging_budget"]) == k:
                out.setdefault(r["method"], []).append(float(r["error_mm"]))
    return {m: np.array(v) for m, v in out.items()}


def rows(prefix: str, plant: str, k: int, label: str) -> list[str]:
    """Per method: per-seed AVG, mean of seeds (bracketed when a seed is missing), pooled
    STD, MAX and the Acc columns."""
    per = {s: errors(f"{prefix}-{plant}-s{s}", k) for s in SEEDS}
    lines = []
    for m in METHODS:
        found = [per[s][m] for s in SEEDS if per[s] and m in per[s]]
        if not found:
            continue
        cells = [f"{per[s][m].mean():.2f}" if per[s] and m in per[s] else "-" for s in SEEDS]
        mean = np.mean([v.mean() for v in found])
        shown = f"**{mean:.2f}**" if len(found) == len(SEEDS) else f"({mean:.2f})"
        a = np.concatenate(found)
        lines.append(f"| {m.upper()} ({label}) | " + " | ".join(cells) + f" | {shown} | "
                     f"{a.std():.2f} | {a.max():.2f} | {100 * np.mean(a <= 1.5):.0f} % | "
                     f"{100 * np.mean(a <= 3.5):.0f} % |")
    return lines


def plot(path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    x = np.arange(len(METHODS))
    w = 0.8 / len(PLOT)
    for ax, plant, title in zip(axes, ("def", "ex"), ("default plant", "example plant"),
                                strict=True):
        for j, (prefix, k, label) in enumerate(PLOT):
            means, sds = [], []
            for m in METHODS:
                per = [errors(f"{prefix}-{plant}-s{s}", k) for s in SEEDS]
                vals = [e[m].mean() for e in per if e and m in e]
                full = len(vals) == len(SEEDS)
                means.append(np.mean(vals) if full else np.nan)
                sds.append(np.std(vals) if full else 0.0)
            ax.bar(x + (j - (len(PLOT) - 1) / 2) * w, means, w, yerr=sds, capsize=2, label=label,
                   color=f"C{j}")
        ax.axhline(1.0, color="k", ls="--", lw=0.8)
        ax.axhline(0.5, color="k", ls=":", lw=0.8)
        ax.set_xticks(x, [m.upper() for m in METHODS])
        ax.set_title(f"Exp 1, 30 targets, {title}")
    axes[0].set_ylabel("mean error over seeds 0, 5, 7 (mm)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--plot":
        plot(sys.argv[2])
    else:
        for plant in ("def", "ex"):
            for k in (0, 2):
                print(f"\n{plant}, k = {k}")
                for prefix, label, ks in ROWS:
                    if k in ks:
                        print("\n".join(rows(prefix, plant, k, label)))
