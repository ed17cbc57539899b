"""Recorded datasets: a CSV of samples plus a JSON manifest.

A dataset lives in a folder holding ``samples.csv`` and ``manifest.json`` (see
docs/dataset-format.md). Row k of a trial holds the state measured at ``time_s`` and the
input commanded right after that measurement, so ``x[k+1] = F(x[k], u[k])`` inside a trial.
Any number of inputs m and states n is allowed; the manifest names which columns they are.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hardware.errors import DatasetError

FORMAT_VERSION = 1
CSV_NAME = "samples.csv"
MANIFEST_NAME = "manifest.json"
TRIAL_COLUMN = "trial"


@dataclass(frozen=True)
class Dataset:
    """Samples as a float table with named columns, and the manifest that describes them.

    ``table`` is row-wise ``(n_samples, n_columns)``. ``input_columns`` (m of them) are the
    commanded inputs, ``state_columns`` (n of them) the measured states.
    """

    columns: tuple[str, ...]
    table: np.ndarray
    input_columns: tuple[str, ...]
    state_columns: tuple[str, ...]
    manifest: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        table = np.asarray(self.table, dtype=float)
        object.__setattr__(self, "table", table)
        if table.ndim != 2 or table.shape[1] != len(self.columns):
            raise DatasetError(
                f"table shape {table.shape} does not match {len(self.columns)} columns"
            )
        if len(set(self.columns)) != len(self.columns):
            raise DatasetError(f"duplicate column names in {list(self.columns)}")
        for role, names in (("input", self.input_columns), ("state", self.state_columns)):
            if not names:
                raise DatasetError(f"a dataset needs at least one {role} column")
            missing = [c for c in names if c not in self.columns]
            if missing:
                raise DatasetError(f"{role} columns {missing} are not in the CSV header")
        if TRIAL_COLUMN not in self.columns:
            raise DatasetError(f"the CSV needs a '{TRIAL_COLUMN}' column")
        bad = ~np.isfinite(table)
        if bad.any():
            row, col = map(int, np.argwhere(bad)[0])
            raise DatasetError(
                f"non-finite value in row {row + 1}, column '{self.columns[col]}'"
            )

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_arrays(
        cls,
        trials: np.ndarray,
        inputs: np.ndarray,
        states: np.ndarray,
        input_columns: Sequence[str],
        state_columns: Sequence[str],
        extra: dict[str, np.ndarray] | None = None,
        manifest: dict[str, Any] | None = None,
    ) -> Dataset:
        """Build from row-wise arrays: trials (S,), inputs (S, m), states (S, n)."""
        inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
        states = np.atleast_2d(np.asarray(states, dtype=float))
        trials = np.asarray(trials, dtype=float).ravel()
        if not (len(trials) == len(inputs) == len(states)):
            raise DatasetError("trials, inputs and states must have the same number of rows")
        extra = extra or {}
        columns = [TRIAL_COLUMN, *extra.keys(), *input_columns, *state_columns]
        blocks = [trials[:, None]]
        blocks += [np.asarray(v, dtype=float).reshape(-1, 1) for v in extra.values()]
        blocks += [inputs, states]
        return cls(
            columns=tuple(columns),
            table=np.hstack(blocks),
            input_columns=tuple(input_columns),
            state_columns=tuple(state_columns),
            manifest=dict(manifest or {}),
        )

    # ----------------------------------------------------------------- access
    def column(self, name: str) -> np.ndarray:
        try:
            return self.table[:, self.columns.index(name)]
        except ValueError:
            raise DatasetError(f"no column '{name}' in this dataset") from None

    def _block(self, names: Sequence[str]) -> np.ndarray:
        return self.table[:, [self.columns.index(c) for c in names]]

    @property
    def trials(self) -> np.ndarray:
        return self.column(TRIAL_COLUMN).astype(int)

    @property
    def inputs(self) -> np.ndarray:
        """Commanded inputs, (S, m)."""
        return self._block(self.input_columns)

    @property
    def states(self) -> np.ndarray:
        """Measured states, (S, n)."""
        return self._block(self.state_columns)

    @property
    def rig_provenance(self) -> dict[str, Any]:
        """The rig the samples were recorded on (``manifest["rig"]``: backend, bench seed,
        plant-config hash, ...); empty for imported data."""
        rig = self.manifest.get("rig")
        return dict(rig) if isinstance(rig, dict) else {}

    @property
    def n_samples(self) -> int:
        return self.table.shape[0]

    @property
    def n_state(self) -> int:
        return len(self.state_columns)

    @property
    def n_input(self) -> int:
        return len(self.input_columns)

    def trial_ids(self) -> list[int]:
        """Trial ids in order of first appearance."""
        _, first = np.unique(self.trials, return_index=True)
        return [int(self.trials[i]) for i in sorted(first)]

    def select_trials(self, ids: Sequence[int]) -> Dataset:
        mask = np.isin(self.trials, list(ids))
        if not mask.any():
            raise DatasetError(f"no samples in trials {list(ids)}")
        return Dataset(self.columns, self.table[mask], self.input_columns,
                       self.state_columns, self.manifest)

    def with_states(self, state_columns: Sequence[str]) -> Dataset:
        """The same samples with another choice of state columns (e.g. position only)."""
        return Dataset(self.columns, self.table, self.input_columns, tuple(state_columns),
                       self.manifest)

    def split_by_trial(self, held_out: Sequence[int] | None = None) -> tuple[Dataset, Dataset]:
        """(train, held-out), split by whole trials; by default the last trial is held out."""
        ids = self.trial_ids()
        if len(ids) < 2:
            raise DatasetError("splitting by trial needs at least two trials")
        held = list(held_out) if held_out is not None else [ids[-1]]
        unknown = [t for t in held if t not in ids]
        if unknown:
            raise DatasetError(f"held-out trials {unknown} are not in the dataset {ids}")
        train = [t for t in ids if t not in held]
        if not train:
            raise DatasetError("every trial is held out; nothing is left to train on")
        return self.select_trials(train), self.select_trials(held)

    def trial_arrays(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per trial, (states (T, n), inputs (T, m)) in recorded order."""
        out = []
        for t in self.trial_ids():
            mask = self.trials == t
            out.append((self.states[mask], self.inputs[mask]))
        return out

    def snapshot_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, U, X_next) one-step pairs that never cross a trial boundary."""
        xs, us, xn = [], [], []
        for states, inputs in self.trial_arrays():
            xs.append(states[:-1])
            us.append(inputs[:-1])
            xn.append(states[1:])
        return np.vstack(xs), np.vstack(us), np.vstack(xn)

    # ----------------------------------------------------------------- persistence
    def csv_bytes(self) -> bytes:
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.columns)
        for row in self.table:
            writer.writerow([_format_number(v) for v in row])
        return buf.getvalue().encode()

    def content_hash(self) -> str:
        """sha256 of the CSV bytes plus the column roles: names the data, not the folder."""
        h = hashlib.sha256(self.csv_bytes())
        h.update(json.dumps([self.input_columns, self.state_columns]).encode())
        return h.hexdigest()

    def save(self, folder: str | Path) -> Path:
        """Write samples.csv and manifest.json into `folder` (created); returns the folder."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        data = self.csv_bytes()
        (folder / CSV_NAME).write_bytes(data)
        manifest = dict(self.manifest)
        manifest.update(
            format_version=FORMAT_VERSION,
            input_columns=list(self.input_columns),
            state_columns=list(self.state_columns),
            n_samples=self.n_samples,
            trial_sizes={str(t): int((self.trials == t).sum()) for t in self.trial_ids()},
            content_hash=self.content_hash(),
        )
        (folder / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2, sort_keys=True))
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> Dataset:
        """Read a dataset folder; the content hash must match the manifest."""
        folder = Path(folder)
        manifest_path = folder / MANIFEST_NAME
        if not manifest_path.is_file():
            raise DatasetError(f"{manifest_path} is missing: not a dataset folder")
        try:
            manifest = json.loads(manifest_path.read_text())
        except json.JSONDecodeError as e:
            raise DatasetError(f"{manifest_path} is not valid JSON: {e}") from e
        for key in ("input_columns", "state_columns"):
            if key not in manifest:
                raise DatasetError(f"{manifest_path} has no '{key}'")
        ds = cls.read_csv(folder / CSV_NAME, manifest["input_columns"],
                          manifest["state_columns"], manifest)
        expected = manifest.get("content_hash")
        if expected and expected != ds.content_hash():
            raise DatasetError(
                f"{folder / CSV_NAME} does not match its manifest's content hash: "
                "the file was changed after recording"
            )
        return ds

    @classmethod
    def read_csv(
        cls,
        path: str | Path,
        input_columns: Sequence[str],
        state_columns: Sequence[str],
        manifest: dict[str, Any] | None = None,
        origin: str | None = None,
    ) -> Dataset:
        """Parse a CSV recorded here or elsewhere (UTF-8, a byte-order mark allowed); every
        error names `origin` (default: the path), its line and column."""
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"CSV file {path} does not exist")
        where = origin or str(path)
        rows = _csv_rows(path.read_bytes(), where)
        if not rows:
            raise DatasetError(f"{where} is empty")
        header = tuple(name.strip() for name in rows[0])
        body = []
        for lineno, row in enumerate(rows[1:], start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                raise DatasetError(
                    f"{where} line {lineno}: {len(row)} fields, the header has {len(header)}"
                )
            values = []
            for name, cell in zip(header, row, strict=True):
                try:
                    values.append(float(cell))
                except ValueError:
                    raise DatasetError(
                        f"{where} line {lineno}, column '{name}': {_cell(cell)} is not a "
                        "number"
                    ) from None
            body.append(values)
        if not body:
            raise DatasetError(f"{where} has a header but no samples")
        table = np.array(body, dtype=float)
        try:
            return cls(header, table, tuple(input_columns), tuple(state_columns),
                       dict(manifest or {}))
        except DatasetError as e:
            raise DatasetError(f"{where}: {e}") from e

    @classmethod
    def import_csv(
        cls,
        path: str | Path,
        input_columns: Sequence[str],
        state_columns: Sequence[str],
        source: str = "imported",
        origin: str | None = None,
    ) -> Dataset:
        """Import data recorded elsewhere; the manifest records where it came from
        (`origin`, the file's name where it was recorded; default: the path)."""
        where = origin or str(path)
        return cls.read_csv(path, input_columns, state_columns,
                            {"source": source, "imported_from": where}, origin=where)


CELL_SHOWN_CHARS = 40  # a bad cell is quoted in the error up to this length


def _cell(cell: str) -> str:
    return repr(cell) if len(cell) <= CELL_SHOWN_CHARS else f"{cell[:CELL_SHOWN_CHARS]!r}..."


def _csv_rows(data: bytes, where: str) -> list[list[str]]:
    """The rows of a UTF-8 CSV; a byte that is not UTF-8, an unterminated quote or an
    oversized field is a DatasetError naming its line."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise DatasetError(f"{where} line {line}: byte 0x{data[e.start]:02x} is not UTF-8 "
                           "text (save the CSV as UTF-8)") from None
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        return list(reader)
    except csv.Error as e:
        raise DatasetError(f"{where} line {reader.line_num}: malformed CSV: {e}") from None


def _format_number(value: float) -> str:
    """Shortest repr that round-trips exactly, integers without a trailing '.0'."""
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))
