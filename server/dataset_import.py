"""Importing a CSV recorded elsewhere as a dataset: one path for the API and the CLI.

``POST /api/v1/datasets/import`` and ``catheter import`` both call :func:`import_dataset`, so
a CSV is refused for the same reasons (size, name, header, numbers, columns, the trial
column) with the same messages, and lands in the same place: ``<data_dir>/datasets/<name>``
and the console's store.
"""

from __future__ import annotations

import re
from pathlib import Path

from hardware.dataset import Dataset
from hardware.errors import DatasetError
from server.db.tables import DatasetRow
from server.registry import ModelRegistry

MAX_CSV_BYTES = 64 * 1024 * 1024
NAME_PATTERN = r"^[\w.-]+$"


def parse_columns(text: str) -> list[str]:
    """``"a, b,c"`` -> ``["a", "b", "c"]``."""
    return [c.strip() for c in text.split(",") if c.strip()]


def check_name(name: str) -> str:
    if not 1 <= len(name) <= 120 or re.fullmatch(NAME_PATTERN, name) is None:
        raise DatasetError(f"dataset name {name!r} must be 1 to 120 letters, digits, '_', "
                           "'.' or '-'")
    return name


def check_size(n_bytes: int) -> None:
    if n_bytes > MAX_CSV_BYTES:
        raise DatasetError(f"the CSV is {n_bytes} bytes; at most {MAX_CSV_BYTES} are accepted")


def import_dataset(registry: ModelRegistry, csv_path: Path, name: str,
                   input_columns: list[str], state_columns: list[str], operator: str,
                   source: str) -> DatasetRow:
    """Validate the CSV at `csv_path`, save it as dataset `name` and record it."""
    check_name(name)
    if Path(csv_path).is_file():
        check_size(Path(csv_path).stat().st_size)
    dataset = Dataset.import_csv(csv_path, input_columns, state_columns, source=source)
    return registry.add_dataset(dataset, name, "imported", operator)
