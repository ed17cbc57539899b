"""`catheter experiment exp1|exp2`: the paper's experiments through the rig session.

Models are trained from a recorded dataset at the start (MBKM, SSM and PCC in well under a
second; NINK and LINK with the chosen preset), position-only for Exp 1 and full pose for
Exp 2, with the chosen setup (``--setup paper`` or ``default``; single options override
parts of it). The session runs the dataset's rig: its bench seed by default, and another
bench seed or plant config is refused. Exp 2 on a plant other than the default one uses
phantom headings derived for that rig and stored beside its dataset. Each run writes
report.md, attempts.csv, trials.jsonl and PNG plots into --out (``--error-budget``:
budget.md, budget.csv, budget.jsonl, budget.png).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from server.commands.collect import rig_config_from_args


def register(parser: argparse.ArgumentParser) -> None:
    from controllers.control import METHODS
    from controllers.experiments.setups import SETUPS
    from controllers.training.device import DEVICE_CHOICES

    parser.add_argument("which", choices=("exp1", "exp2"), help="Exp 1 (Table I) or Exp 2 "
                        "(Table II)")
    parser.add_argument("--dataset", type=Path, required=True,
                        help="dataset folder to train the models on (catheter collect)")
    parser.add_argument("--methods", default=None,
                        help=f"comma-separated methods (default {','.join(METHODS)})")
    parser.add_argument("--device", choices=DEVICE_CHOICES, default="auto",
                        help="where NINK and LINK train: auto takes CUDA when torch sees it")
    parser.add_argument("--setup", choices=sorted(SETUPS), default="default",
                        help="training and control setup: 'paper' reproduces the first "
                             "tables of docs/results.md, 'default' is the one that measured "
                             "best (controllers/experiments/setups.py)")
    parser.add_argument("--preset", default=None, help="training preset for NINK and LINK "
                        "(default: the setup's)")
    parser.add_argument("--delays", type=int, default=None,
                        help="delay coordinates of x and u for the lifted models")
    parser.add_argument("--ensemble", type=int, default=None,
                        help="models per NINK/LINK method, trained with seeds s, s + 1, ...; "
                        "the plan is their mean (default: the setup's)")
    parser.add_argument("--out", type=Path, default=None, help="report folder "
                        "(default data/experiments/<exp>)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the targets, the starts and the training")
    parser.add_argument("--bench-seed", type=int, default=None,
                        help="seed of the simulated bench (the catheter's fabrication); "
                             "default: the dataset's, and any other is refused")
    parser.add_argument("--steps", type=int, default=40, help="control steps per plan (2 Hz)")
    parser.add_argument("--targets", type=int, default=6, help="Exp 1: number of targets")
    parser.add_argument("--attempts", type=int, default=8, help="Exp 2: attempts per target")
    parser.add_argument("--imaging", default="0",
                        help="imaging budgets, comma-separated (Exp 1: one table each; "
                             "Exp 2: the first is used)")
    parser.add_argument("--error-budget", action="store_true",
                        help="Exp 1: split each attempt's error into planning, steady-state "
                             "map, path, creep and tracking (budget.md)")
    parser.add_argument("--twins", action="store_true",
                        help="Exp 1: replay each imaged attempt's first plan open loop from "
                             "rest too, its open-loop twin (report: the worst excess over it)")
    parser.add_argument("--hold-s", type=float, default=60.0,
                        help="error budget: how long the final pressures are held (s)")
    parser.add_argument("--mpc-horizon", type=int, default=None, help="MPC horizon (steps)")
    parser.add_argument("--eps", type=float, default=None, help="OSQP eps_abs and eps_rel")
    parser.add_argument("--monotone", action=argparse.BooleanOptionalAction, default=None,
                        help="monotone MPC plans (each chamber one way, toward the target)")
    parser.add_argument("--dither-kpa", type=float, default=None,
                        help="approach the final pressure by a decaying dither of this first "
                             "swing (0: none, the paper's)")
    parser.add_argument("--dither-swings", type=int, default=6,
                        help="control periods the dither takes")
    parser.add_argument("--guard", action=argparse.BooleanOptionalAction, default=None,
                        help="the image guard for images while moving (runs the open-loop "
                             "plan again from rest when a re-plan misses its aim by more than "
                             "2 mm)")
    parser.add_argument("--images", choices=("moving", "rest"), default=None,
                        help="take the images while the plan runs (the paper's) or of the "
                             "settled tip, keeping the corrections only if the end measures "
                             "no worse than the open loop (docs/control.md)")
    parser.add_argument("--plant-config", type=Path, default=None,
                        help="plant-config JSON for the simulated bench")
    parser.add_argument("--sim-link-timeout-s", type=float, default=0.5,
                        help="simulated bench: the driver's wait for each reply (raise it on "
                             "a loaded machine)")
    parser.add_argument("--serial-port", default=None, help="run on the real rig")
    parser.add_argument("--camera", default=None, help="camera index or path (real rig)")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="camera calibration JSON (real rig)")


def chosen_setup(args: argparse.Namespace):
    """The named setup with the command line's single overrides."""
    from controllers.control import NO_GUARD, PLAN_MISS_GUARD, REST_GUARD, Approach
    from controllers.experiments.setups import setup_named
    from hardware.errors import ConfigError

    setup = setup_named(args.setup)
    mpc = {k: v for k, v in (("horizon", args.mpc_horizon), ("eps", args.eps),
                             ("monotone", args.monotone)) if v is not None}
    train = {} if args.delays is None else {"delays": args.delays}
    approach = None if args.dither_kpa is None else Approach(args.dither_kpa,
                                                               args.dither_swings)
    if args.images == "rest":
        if args.guard:
            raise ConfigError("--guard belongs to images taken while moving; images at rest "
                              "check their corrections by the outcome")
        guard = REST_GUARD
    elif args.images == "moving" or args.guard is not None:
        guard = PLAN_MISS_GUARD if args.guard else NO_GUARD
    else:
        guard = None
    setup = setup.with_overrides(train=train, mpc=mpc, approach=approach, guard=guard)
    if args.preset is not None:
        setup = replace(setup, preset=args.preset)
    if args.ensemble is not None:
        setup = replace(setup, ensemble=args.ensemble)
    return setup


def run(args: argparse.Namespace) -> int:
    from controllers.control import METHOD_KINDS, METHODS, build_controller
    from controllers.control.ensemble import EnsembleController
    from controllers.experiments import (
        Exp1Config,
        Exp2Config,
        check_same_rig,
        dataset_bench_seed,
        run_error_budget,
        run_exp1,
        run_exp2,
    )
    from controllers.experiments.headings import phantom_for_rig
    from controllers.phantom import load_phantom
    from controllers.training import train_model
    from hardware.dataset import Dataset
    from hardware.errors import ConfigError
    from hardware.session import open_session

    methods = [m.strip() for m in (args.methods or ",".join(METHODS)).split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHOD_KINDS]
    if unknown:
        raise ConfigError(f"unknown methods {unknown}; choose from {sorted(METHOD_KINDS)}")
    if args.error_budget and args.which != "exp1":
        raise ConfigError("--error-budget belongs to Exp 1")
    budgets = tuple(int(b) for b in args.imaging.split(",") if b.strip())
    setup = chosen_setup(args)
    out = args.out or Path("data/experiments") / args.which
    dataset = Dataset.load(args.dataset)
    columns = ("x_mm", "y_mm") if args.which == "exp1" else None
    owner = f"experiment {args.which}"
    recorded_seed = dataset_bench_seed(dataset)
    bench_seed = args.bench_seed if args.bench_seed is not None else recorded_seed
    rig = rig_config_from_args(args, bench_seed)
    phantom = None
    if args.which == "exp2":
        # a session of its own, so that a run deriving the headings and one reading them
        # put the same rig history before the attempts
        with open_session(rig) as session, session.claim("phantom headings"):
            check_same_rig(dataset, session.provenance(), f"dataset {args.dataset}")
            phantom = phantom_for_rig(session, load_phantom(), args.dataset)
    with open_session(rig) as session, session.claim(owner):
        check_same_rig(dataset, session.provenance(), f"dataset {args.dataset}")
        controllers = {}
        for method in methods:
            members = []
            for i in range(setup.members_of(method)):
                model, report = train_model(METHOD_KINDS[method], dataset,
                                            preset=setup.preset, seed=args.seed + i,
                                            state_columns=columns, device=args.device,
                                            **setup.train_overrides)
                print(f"trained {method} ({METHOD_KINDS[method]}, seed {args.seed + i}) in "
                      f"{report.wall_time_s:.1f} s")
                options = {} if method == "pcc" else {"settings": setup.mpc}
                members.append(build_controller(method, model, session.limits,
                                                session.config.control_period_s, **options))
            controllers[method] = (members[0] if len(members) == 1
                                   else EnsembleController(members))

        def show(item) -> None:
            r = item.result
            angle = "" if r.error_deg is None else f", {r.error_deg:.1f} deg"
            print(f"{item.method} target {item.target_id} attempt {item.attempt} "
                  f"(k={item.imaging_budget}, {item.status}): {r.error_mm:.2f} mm{angle}")

        def show_budget(entry) -> None:
            parts = ", ".join(f"{p} {entry.magnitude(p):.2f}" for p in entry.parts
                              if entry.parts[p] is not None)
            print(f"{entry.method} target {entry.target_id} (k={entry.imaging_budget}, "
                  f"{entry.status}): {entry.error_mm:.2f} mm = {parts}; residual "
                  f"{float(abs(entry.residual).max()):.2f}")

        if args.which == "exp1":
            config = Exp1Config(n_targets=args.targets, seed=args.seed, steps=args.steps,
                                imaging_budgets=budgets, approach=setup.approach,
                                guard=setup.guard, replay_twins=args.twins)
            if args.error_budget:
                outcome = run_error_budget(session, controllers, out, config, args.hold_s,
                                           progress=show_budget)
            else:
                outcome = run_exp1(session, controllers, out, config, progress=show)
        else:
            config = Exp2Config(attempts=args.attempts, seed=args.seed, steps=args.steps,
                                imaging_budget=budgets[0], approach=setup.approach,
                                guard=setup.guard)
            outcome = run_exp2(session, controllers, out, config, phantom=phantom,
                               progress=show)
    print(f"report: {outcome.files['report']}")
    return 0
