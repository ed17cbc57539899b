"""The plot of docs/results.md's third round: each imaged attempt's error against its open-loop
twin's, images while moving against images at rest.

Run: ``python docs/results/twins.py PNG``. Folders (trials.jsonl with twin errors):
``/tmp/g4/A-no-guard-s<seed>`` and ``/tmp/g4/R-k2-s<seed>`` (selection seeds 10, 11) and
``/tmp/g4/rest-<plant>-s<seed>`` (reported seeds 0, 5, 7).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

BOUND_MM = 0.5
PANELS = (("selection seeds 10, 11: images while moving, k = 2",
           [f"/tmp/g4/A-no-guard-s{s}" for s in (10, 11)]),
          ("selection seeds 10, 11: images at rest, k = 2",
           [f"/tmp/g4/R-k2-s{s}" for s in (10, 11)]),
          ("reported seeds 0, 5, 7, both plants: at rest, k = 2",
           [f"/tmp/g4/rest-{p}-s{s}" for p in ("def", "ex") for s in (0, 5, 7)]))


def pairs(folders: list[str], k: int = 2) -> dict[str, np.ndarray]:
    """Per method: (twin error, attempt error) rows in mm."""
    out: dict[str, list[tuple[float, float]]] = {}
    for folder in folders:
        for line in Path(folder, "trials.jsonl").read_text().splitlines():
            r = json.loads(line)
            if r["imaging_budget"] == k:
                out.setdefault(r["method"], []).append((r["twin_error_mm"], r["error_mm"]))
    return {m: np.array(v) for m, v in out.items()}


def main(path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), sharex=True, sharey=True)
    for ax, (title, folders) in zip(axes, PANELS, strict=True):
        for j, (method, xy) in enumerate(sorted(pairs(folders).items())):
            ax.scatter(xy[:, 0], xy[:, 1], s=8, alpha=0.6, color=f"C{j}", label=method.upper())
        line = np.array([0.0, 25.0])
        ax.plot(line, line, "k-", lw=0.8)
        ax.plot(line, line + BOUND_MM, "k--", lw=0.8, label=f"twin + {BOUND_MM} mm")
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("open-loop twin's error (mm)")
    axes[0].set_ylabel("imaged attempt's error (mm)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1])
