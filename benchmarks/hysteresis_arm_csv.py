"""A 3-input soft arm with hysteresis, written as a CSV and imported like a lab's recording.

The simulated bench has two chambers, so the training benchmarks of a 3-input, 2-D-position
dataset (like a lab's soft arm filmed from above) use this known system instead:

* three chambers at 0, 120 and 240 degrees around one 60 mm constant-curvature segment;
* each chamber's pressure q_i passes a Prandtl-Ishlinskii operator (play operators of
  half-widths 0, 2, 4 and 6 kPa, weights 0.4, 0.25, 0.2, 0.15: rate-independent hysteresis),
  a smooth dead band near 0 kPa and a saturation, then a first-order lag (0.25 s) plus a
  slower creep part (3 s, 15 % of the response);
* the three chamber responses add as vectors in the base plane: their sum sets the bending
  direction phi and the bend angle theta (up to about 1.2 rad);
* the tip, seen along the base axis, sits at (L / theta)(1 - cos theta)(cos phi, sin phi) mm,
  observed with 0.05 mm noise, at 12 Hz.

Pressures follow a random walk (steps of 0 to 4 kPa, kept in 0..60 kPa), one walk per trial.
Everything is seeded (np.random.SeedSequence(seed)); the same seed writes the same bytes.

    python -m benchmarks.hysteresis_arm_csv --csv /tmp/arm.csv --dataset /tmp/arm
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from hardware.dataset import Dataset

RATE_HZ = 12.0
LENGTH_MM = 60.0
MAX_KPA = 60.0
CHAMBER_ANGLES_RAD = np.radians([0.0, 120.0, 240.0])
PLAY_HALF_WIDTHS_KPA = np.array([0.0, 2.0, 4.0, 6.0])
PLAY_WEIGHTS = np.array([0.4, 0.25, 0.2, 0.15])
FAST_TAU_S, CREEP_TAU_S, CREEP_SHARE = 0.25, 3.0, 0.15
NOISE_MM = 0.05
INPUT_COLUMNS = ("p1_cmd_kpa", "p2_cmd_kpa", "p3_cmd_kpa")
STATE_COLUMNS = ("x_mm", "y_mm")
DEFAULT_TRIALS = (3232,) * 14


def play(q_kpa: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """One step of the play operators: outputs (chambers, operators) for q (chambers,)."""
    q = q_kpa[:, None]
    return np.clip(previous, q - PLAY_HALF_WIDTHS_KPA, q + PLAY_HALF_WIDTHS_KPA)


def static_bend_rad(effective_kpa: np.ndarray) -> np.ndarray:
    """Dead band near 0 kPa, saturation at the top: the bend each chamber drives toward."""
    dead = np.logaddexp(0.0, (effective_kpa - 8.0) / 3.0) * 3.0
    return 1.2 * np.tanh(dead / 35.0)


def tip_xy_mm(bend: np.ndarray) -> np.ndarray:
    """Tip (x, y) in mm, seen along the base axis, for the chambers' bends (3,)."""
    vector = bend @ np.column_stack([np.cos(CHAMBER_ANGLES_RAD), np.sin(CHAMBER_ANGLES_RAD)])
    theta = float(np.hypot(*vector))
    phi = float(np.arctan2(vector[1], vector[0]))
    radial = LENGTH_MM * theta / 2.0 if theta < 1e-9 else LENGTH_MM * (1 - np.cos(theta)) / theta
    return np.array([radial * np.cos(phi), radial * np.sin(phi)])


def simulate_trial(rng: np.random.Generator, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(inputs (steps, 3) kPa, states (steps, 2) mm) of one trial from rest."""
    dt = 1.0 / RATE_HZ
    fast_rate, creep_rate = dt / FAST_TAU_S, dt / CREEP_TAU_S
    operators = np.zeros((3, len(PLAY_HALF_WIDTHS_KPA)))
    fast, creep = np.zeros(3), np.zeros(3)
    q = np.zeros(3)
    inputs, states = np.empty((steps, 3)), np.empty((steps, 2))
    for k in range(steps):
        bend = (1.0 - CREEP_SHARE) * fast + CREEP_SHARE * creep
        states[k] = tip_xy_mm(bend) + rng.normal(0.0, NOISE_MM, size=2)
        q = np.clip(q + rng.choice([-1.0, 1.0], size=3) * rng.integers(0, 5, size=3), 0.0,
                    MAX_KPA)
        inputs[k] = q
        operators = play(q, operators)
        target = static_bend_rad(operators @ PLAY_WEIGHTS)
        fast += fast_rate * (target - fast)
        creep += creep_rate * (target - creep)
    return inputs, states


def write_csv(path: Path, trial_sizes: tuple[int, ...], seed: int) -> Path:
    """The CSV a lab would export: trial, time_s, three commanded pressures, tip x and y."""
    path.parent.mkdir(parents=True, exist_ok=True)
    streams = np.random.SeedSequence(seed).spawn(len(trial_sizes))
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["trial", "time_s", *INPUT_COLUMNS, *STATE_COLUMNS])
        for trial, (size, stream) in enumerate(zip(trial_sizes, streams, strict=True)):
            inputs, states = simulate_trial(np.random.default_rng(stream), size)
            for k in range(size):
                writer.writerow([trial, f"{k / RATE_HZ:.4f}",
                                 *(f"{v:.2f}" for v in inputs[k]),
                                 *(f"{v:.4f}" for v in states[k])])
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--csv", type=Path, required=True, help="CSV file to write")
    parser.add_argument("--dataset", type=Path, default=None,
                        help="also import the CSV (Dataset.import_csv) into this folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trials", default=",".join(map(str, DEFAULT_TRIALS)),
                        help="comma-separated samples per trial (default 14 x 3,232)")
    args = parser.parse_args(argv)
    sizes = tuple(int(s) for s in args.trials.split(",") if s.strip())
    write_csv(args.csv, sizes, args.seed)
    print(f"wrote {sum(sizes)} samples in {len(sizes)} trials to {args.csv} (seed {args.seed})")
    if args.dataset is not None:
        dataset = Dataset.import_csv(args.csv, INPUT_COLUMNS, STATE_COLUMNS,
                                     source=f"benchmarks.hysteresis_arm_csv, seed {args.seed}")
        folder = dataset.save(args.dataset)
        print(f"imported into {folder}: content hash {dataset.content_hash()[:16]}")


if __name__ == "__main__":
    main(sys.argv[1:])
