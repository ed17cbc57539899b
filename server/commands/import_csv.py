"""`catheter import CSV --inputs a,b --states x,y`: a CSV recorded elsewhere as a dataset.

The command-line twin of ``POST /api/v1/datasets/import``: the same checks, parse and
storage (server/dataset_import.py; the API parses in a child process, this command in its
own), into the console's data folder and store, so `catheter serve` lists it and
`catheter train --dataset <data_dir>/datasets/<name>` trains on it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from server.commands.store import add_store_arguments, open_registry, settings_from_args


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("csv", type=Path, help="CSV file: a header row, numbers, a 'trial' "
                        "column (docs/dataset-format.md)")
    parser.add_argument("--inputs", required=True,
                        help="comma-separated input columns (the commanded pressures, kPa)")
    parser.add_argument("--states", required=True,
                        help="comma-separated state columns (e.g. x_mm,y_mm,theta_deg)")
    parser.add_argument("--name", default=None, help="dataset name (default: the file's stem)")
    parser.add_argument("--operator", default=None, help="recorded as who imported it")
    add_store_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from server.dataset_import import import_csv_file, parse_columns

    settings = settings_from_args(args)
    name = args.name or args.csv.stem
    operator = args.operator or settings.operator
    with open_registry(settings) as registry:
        row = import_csv_file(registry, args.csv, name, parse_columns(args.inputs),
                             parse_columns(args.states), operator,
                             source=f"cli import by {operator}")
    print(f"dataset {row.name} (id {row.id}): {row.n_samples} samples in {row.n_trials} "
          f"trials, inputs {', '.join(row.input_columns)}, states "
          f"{', '.join(row.state_columns)}")
    print(f"  saved in {row.path}, content hash {row.content_hash[:16]}")
    return 0
