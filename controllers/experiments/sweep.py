"""Setting selection: Exp 1 at k = 0 over datasets, training variants and control variants.

Defaults are chosen on selection seeds (10 and up), never on the reported ones
(docs/results.md). One process trains each (dataset, training variant, method) once and
runs every control variant on the same target pressures (their settled tips move by a few
tenths of a mm with the rig's hysteresis history), so the variants differ in one thing.
Run: ``python -m controllers.experiments.sweep --datasets D1,D2 --train d0,d2 --control
lift,eq --out sweep.json`` (each dataset's bench seed and plant config are its own; the
targets and training use the bench seed the dataset was collected with; ``--plant-config``
names the datasets' plant).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from controllers.control import METHOD_KINDS, NO_APPROACH, Approach, build_controller
from controllers.control.ensemble import EnsembleController
from controllers.experiments.exp1 import Exp1Config, run_exp1
from controllers.experiments.provenance import check_same_rig
from controllers.mpc import PAPER_MPC, MPCSettings
from hardware.dataset import Dataset
from hardware.session import RigConfig, open_session

TRAIN_VARIANTS: dict[str, dict[str, Any]] = {
    "d0": {"delays": 0, "monomial_degree": 4},
    "d1": {"delays": 1, "monomial_degree": 2},
    "d2": {"delays": 2, "monomial_degree": 2},
    "d4": {"delays": 4, "monomial_degree": 2},
    "d2-u2400": {"delays": 2, "monomial_degree": 2, "max_updates": 2400},
    "d2-u3600": {"delays": 2, "monomial_degree": 2, "max_updates": 3600},
    "d2-r40": {"delays": 2, "monomial_degree": 2, "horizon": 40},
    "d2-e60": {"delays": 2, "monomial_degree": 2, "max_epochs": 60},
    "d2-ens3": {"delays": 2, "monomial_degree": 2},
}
"""Training overrides of the ``fast`` preset: delays of x and u (MBKM's degree with them),
a larger update budget (``-u``: the preset's is 1,200), a longer R-step loss (``-r``) or
the earlier epoch budget (``-e60``: 60 passes, 720 updates on the paper's 2,586 samples).
``-ensN`` trains N models per method (training seeds s, s + 1, ...) and plans with their
mean (controllers/control/ensemble.py)."""


def ensemble_size(variant: str) -> int:
    """How many models a training variant trains per method (``-ensN``; 1 otherwise)."""
    _, _, tail = variant.rpartition("-ens")
    return int(tail) if tail.isdigit() else 1

CONTROL_VARIANTS: dict[str, tuple[MPCSettings, Approach]] = {
    "lift": (PAPER_MPC, NO_APPROACH),
    "lift-mono": (MPCSettings(target="lift", monotone=True), NO_APPROACH),
    "eq": (MPCSettings(target="equilibrium"), NO_APPROACH),
    "eq-mono": (MPCSettings(target="equilibrium", monotone=True), NO_APPROACH),
    "eq-dither": (MPCSettings(target="equilibrium"), Approach(10.0, 6)),
    "eq-h40": (MPCSettings(target="equilibrium", horizon=40), NO_APPROACH),
    "eq-eps5": (MPCSettings(target="equilibrium", eps=1e-5), NO_APPROACH),
    "eq-ref1": (MPCSettings(target="equilibrium", reference_weight=1.0), NO_APPROACH),
}
"""MPC settings and final approach; ``lift`` is the paper's (eq. 13, lifted target)."""


def sweep(folder: Path, train: list[str], control: list[str], methods: list[str],
          n_targets: int, out_dir: Path, plant_config: Path | None = None
          ) -> list[dict[str, Any]]:
    """One row per (training variant, control variant, method): mean and max error (mm)."""
    from controllers.training import train_model

    dataset = Dataset.load(folder)
    seed = int(dataset.rig_provenance["seed"])
    rows = []
    rig = RigConfig(seed=seed, plant_config_path=plant_config, sim_link_timeout_s=5.0)
    with open_session(rig) as session, session.claim("sweep"):
        check_same_rig(dataset, session.provenance(), f"dataset {folder}")
        for t in train:
            models = {m: [train_model(METHOD_KINDS[m], dataset, preset="fast", seed=seed + i,
                                      state_columns=("x_mm", "y_mm"), **TRAIN_VARIANTS[t])[0]
                          for i in range(ensemble_size(t))]
                      for m in methods}
            for c in control:
                settings, approach = CONTROL_VARIANTS[c]
                controllers = {}
                for m, members in models.items():
                    built = [build_controller(m, model, session.limits,
                                              session.config.control_period_s,
                                              **({} if m == "pcc" else {"settings": settings}))
                             for model in members]
                    controllers[m] = built[0] if len(built) == 1 else EnsembleController(built)
                config = Exp1Config(n_targets=n_targets, seed=seed, approach=approach)
                outcome = run_exp1(session, controllers, out_dir / f"{t}-{c}", config)
                for m in methods:
                    err = np.array([a.result.error_mm for a in outcome.attempts
                                    if a.method == m])
                    rows.append({"dataset": str(folder), "seed": seed, "train": t,
                                 "control": c, "method": m, "avg_mm": float(err.mean()),
                                 "max_mm": float(err.max())})
                    print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", required=True, help="comma-separated dataset folders")
    parser.add_argument("--train", default="d0", help=f"of {sorted(TRAIN_VARIANTS)}")
    parser.add_argument("--control", default="lift", help=f"of {sorted(CONTROL_VARIANTS)}")
    parser.add_argument("--methods", default="nnkm,lnkm")
    parser.add_argument("--targets", type=int, default=30)
    parser.add_argument("--plant-config", type=Path, default=None,
                        help="the datasets' plant config (default: the default plant)")
    parser.add_argument("--out", type=Path, required=True, help="JSON lines of the rows")
    args = parser.parse_args(argv)
    split = lambda s: [v.strip() for v in s.split(",") if v.strip()]  # noqa: E731
    rows = []
    for folder in split(args.datasets):
        rows += sweep(Path(folder), split(args.train), split(args.control),
                      split(args.methods), args.targets, args.out.with_suffix(""),
                      args.plant_config)
    args.out.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
