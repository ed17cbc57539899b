"""Are the trained weights bit for bit those of a reference run? A guard for speed work.

A change meant only to make training cheaper must not move a single bit of the weights:
the project's accuracy figures were measured on these exact models. ``--save`` trains
NINK and LINK (fast preset; by default seeds 0 and 1, full pose and x-y) and stores every
parameter of each network, with the exported numpy A and B, in an .npz; ``--compare``
trains them again with the code checked out now and says which arrays differ
(``np.array_equal``). Run ``--save`` on the code before the change, ``--compare`` after.

    python -m benchmarks.check_weights --dataset DIR --save /tmp/weights-main.npz
    python -m benchmarks.check_weights --dataset DIR --compare /tmp/weights-main.npz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from controllers.training.parallel import TrainJob, train_jobs
from hardware.dataset import Dataset

STATES = {"pose": None, "xy": ("x_mm", "y_mm")}


def trained_weights(dataset: Dataset, kinds: list[str], seeds: list[int],
                    processes: int | None) -> dict[str, np.ndarray]:
    """{"<kind>-<states>-seed<s>/<array>": array} of every job (parallel gives serial's
    weights, tested)."""
    jobs = [TrainJob(kind, columns, seed) for kind in kinds for seed in seeds
            for columns in STATES.values()]
    names = {None: "pose", STATES["xy"]: "xy"}
    arrays: dict[str, np.ndarray] = {}
    for index, (model, _) in train_jobs(dataset, jobs, processes):
        job = jobs[index]
        prefix = f"{job.kind}-{names[job.state_columns]}-seed{job.seed}"
        inner = getattr(model, "inner", model)  # the delay embedding's model
        for key, value in inner.net.state_dict().items():
            arrays[f"{prefix}/{key}"] = value.numpy().copy()
        arrays[f"{prefix}/numpy_A"], arrays[f"{prefix}/numpy_B"] = inner.A, inner.B
    return arrays


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--dataset", type=Path, required=True, help="dataset folder")
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--save", type=Path, help="write the weights to this .npz")
    action.add_argument("--compare", type=Path, help="compare with the weights in this .npz")
    parser.add_argument("--kinds", nargs="+", default=["nink", "link"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--processes", type=int, default=None,
                        help="worker processes (default: one per core)")
    args = parser.parse_args(argv or [])
    arrays = trained_weights(Dataset.load(args.dataset), args.kinds, args.seeds,
                             args.processes)
    if args.save is not None:
        np.savez(args.save, **arrays)
        print(f"{len(arrays)} arrays saved to {args.save}")
        return 0
    with np.load(args.compare) as reference:
        expected = {k: reference[k] for k in reference.files}
    missing = sorted(expected.keys() ^ arrays.keys())
    differ = sorted(k for k in expected.keys() & arrays.keys()
                    if not np.array_equal(expected[k], arrays[k]))
    for key in missing:
        print(f"  only in one of the two: {key}")
    for key in differ:
        print(f"  differs: {key} (max |diff| "
              f"{float(np.max(np.abs(expected[key] - arrays[key]))):.3g})")
    same = not missing and not differ
    print(f"{len(arrays)} arrays: " + ("BITWISE EQUAL to the reference" if same
                                       else "WEIGHTS DIFFER from the reference"))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
