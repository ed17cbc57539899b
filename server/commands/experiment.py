"""`catheter experiment exp1|exp2`: the paper's experiments through the rig session.

Models are trained from a recorded dataset at the start (MBKM, SSM and PCC in well under a
second; NINK and LINK with the chosen preset), position-only for Exp 1 and full pose for
Exp 2. Each run writes report.md, attempts.csv, trials.jsonl and PNG plots into --out.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from server.commands.collect import rig_config_from_args


def register(parser: argparse.ArgumentParser) -> None:
    from controllers.control import METHODS
    from controllers.training.device import DEVICE_CHOICES

    parser.add_argument("which", choices=("exp1", "exp2"), help="Exp 1 (Table I) or Exp 2 "
                        "(Table II)")
    parser.add_argument("--dataset", type=Path, required=True,
                        help="dataset folder to train the models on (catheter collect)")
    parser.add_argument("--methods", default=None,
                        help=f"comma-separated methods (default {','.join(METHODS)})")
    parser.add_argument("--preset", default="fast", help="training preset for NINK and LINK")
    parser.add_argument("--device", choices=DEVICE_CHOICES, default="auto",
                        help="where NINK and LINK train: auto takes CUDA when torch sees it")
    parser.add_argument("--out", type=Path, default=None, help="report folder "
                        "(default data/experiments/<exp>)")
    parser.add_argument("--seed", type=int, default=0, help="seed of targets, starts, training")
    parser.add_argument("--steps", type=int, default=40, help="control steps per plan (2 Hz)")
    parser.add_argument("--targets", type=int, default=6, help="Exp 1: number of targets")
    parser.add_argument("--attempts", type=int, default=8, help="Exp 2: attempts per target")
    parser.add_argument("--imaging", default="0",
                        help="imaging budgets, comma-separated (Exp 1: one table each; "
                             "Exp 2: the first is used)")
    parser.add_argument("--plant-config", type=Path, default=None,
                        help="plant-config JSON for the simulated bench")
    parser.add_argument("--serial-port", default=None, help="run on the real rig")
    parser.add_argument("--camera", default=None, help="camera index or path (real rig)")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="camera calibration JSON (real rig)")


def run(args: argparse.Namespace) -> int:
    from controllers.control import METHOD_KINDS, METHODS, build_controller
    from controllers.experiments import Exp1Config, Exp2Config, run_exp1, run_exp2
    from controllers.training import train_model
    from hardware.dataset import Dataset
    from hardware.errors import ConfigError
    from hardware.session import open_session

    methods = [m.strip() for m in (args.methods or ",".join(METHODS)).split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHOD_KINDS]
    if unknown:
        raise ConfigError(f"unknown methods {unknown}; choose from {sorted(METHOD_KINDS)}")
    budgets = tuple(int(b) for b in args.imaging.split(",") if b.strip())
    out = args.out or Path("data/experiments") / args.which
    dataset = Dataset.load(args.dataset)
    columns = ("x_mm", "y_mm") if args.which == "exp1" else None
    owner = f"experiment {args.which}"
    with open_session(rig_config_from_args(args)) as session, session.claim(owner):
        controllers = {}
        for method in methods:
            model, report = train_model(METHOD_KINDS[method], dataset, preset=args.preset,
                                        seed=args.seed, state_columns=columns,
                                        device=args.device)
            print(f"trained {method} ({METHOD_KINDS[method]}) in {report.wall_time_s:.1f} s")
            controllers[method] = build_controller(method, model, session.limits,
                                                   session.config.control_period_s)

        def show(item) -> None:
            r = item.result
            angle = "" if r.error_deg is None else f", {r.error_deg:.1f} deg"
            print(f"{item.method} target {item.target_id} attempt {item.attempt} "
                  f"(k={item.imaging_budget}, {item.status}): {r.error_mm:.2f} mm{angle}")

        if args.which == "exp1":
            config = Exp1Config(n_targets=args.targets, seed=args.seed, steps=args.steps,
                                imaging_budgets=budgets)
            outcome = run_exp1(session, controllers, out, config, progress=show)
        else:
            config = Exp2Config(attempts=args.attempts, seed=args.seed, steps=args.steps,
                                imaging_budget=budgets[0])
            outcome = run_exp2(session, controllers, out, config, progress=show)
    print(f"report: {outcome.files['report']}")
    return 0
