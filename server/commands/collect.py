"""`catheter collect`: record a dataset with a named protocol through the rig session."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from hardware.collect import (
    DEFAULT_PROTOCOL,
    DEFAULT_TRIAL_SET,
    PROTOCOLS,
    TRIAL_SETS,
    CollectionInterruptedError,
    CollectionProtocol,
    collect_dataset,
    trial_sizes_of,
)
from hardware.session import RigConfig, open_session

DEFAULT_OUT = Path("data/datasets/default")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="dataset folder")
    parser.add_argument("--plant-config", type=Path, default=None,
                        help="plant-config JSON for the simulated bench (docs/plant-config.md)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bench and protocol")
    parser.add_argument("--protocol", choices=list(PROTOCOLS), default=DEFAULT_PROTOCOL,
                        help="collection protocol: 'paper' is the paper's random walk "
                             "(reproduces its tables); the others add holds "
                             f"(default {DEFAULT_PROTOCOL}, docs/models.md)")
    parser.add_argument("--trials", default=DEFAULT_TRIAL_SET,
                        help=f"samples per trial: one of {sorted(TRIAL_SETS)} (paper: "
                        "500,500,500,500,586, reproduces the paper's tables; paper3x: "
                        f"14 x 500 + 586) or comma-separated counts (default "
                        f"{DEFAULT_TRIAL_SET}, docs/results.md)")
    parser.add_argument("--serial-port", default=None, help="collect from the real rig")
    parser.add_argument("--camera", default=None, help="camera index or path (real rig)")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="camera calibration JSON (real rig)")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    sizes = trial_sizes_of(args.trials)
    protocol = CollectionProtocol(**{**PROTOCOLS[args.protocol].model_dump(),
                                     "trial_sizes": sizes})
    config = rig_config_from_args(args)
    started = time.perf_counter()
    with open_session(config) as session, session.claim("catheter collect"), \
            tqdm(total=protocol.n_samples, unit="sample", desc="collecting") as bar:
        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

        try:
            dataset = collect_dataset(session, protocol, seed=args.seed, progress=progress)
        except CollectionInterruptedError as e:
            if e.partial is not None:
                kept = e.partial.save(args.out.with_name(args.out.name + ".partial"))
                print(f"kept the {e.partial.n_samples} samples recorded so far in {kept}")
            raise
    folder = dataset.save(args.out)
    elapsed = time.perf_counter() - started
    _print_summary(dataset, folder, elapsed)
    return 0


def rig_config_from_args(args: argparse.Namespace, bench_seed: int | None = None) -> RigConfig:
    """The rig of the command line; `bench_seed` (default ``args.seed``) seeds the bench."""
    seed = args.seed if bench_seed is None else bench_seed
    if args.serial_port:
        camera = int(args.camera) if args.camera and args.camera.isdigit() else args.camera
        return RigConfig(backend="serial", serial_port=args.serial_port, camera_source=camera,
                         calibration_path=args.calibration, seed=seed)
    return RigConfig(plant_config_path=args.plant_config, seed=seed,
                     sim_link_timeout_s=getattr(args, "sim_link_timeout_s", 0.5))


def _print_summary(dataset, folder: Path, elapsed_s: float) -> None:
    states, inputs = dataset.states, dataset.inputs
    print(f"dataset written to {folder.resolve()}")
    print(f"  {dataset.n_samples} samples in {len(dataset.trial_ids())} trials, "
          f"collected in {elapsed_s:.1f} s wall time")
    for name, col in zip(dataset.state_columns, states.T, strict=True):
        print(f"  {name:>10}: {col.min():8.2f} .. {col.max():8.2f}")
    for name, col in zip(dataset.input_columns, inputs.T, strict=True):
        print(f"  {name:>10}: {col.min():8.2f} .. {col.max():8.2f}")
    print(f"  content hash {dataset.content_hash()[:16]}")
