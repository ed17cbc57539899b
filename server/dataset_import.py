"""Importing a CSV recorded elsewhere as a dataset: one path for the API and the CLI.

``POST /api/v1/datasets/import`` and ``catheter import`` refuse a CSV for the same reasons
(name, size, header, numbers, columns, the trial column) with the same messages, and land
it the same way: :func:`write_dataset_folder` parses it and writes a staged folder, which
:meth:`~server.registry.ModelRegistry.add_imported_dataset` moves to
``<data_dir>/datasets/<name>`` and records from its manifest.

The API runs the parse in a child process (``python -m server.dataset_import``; the request
body streams into its stdin, it prints one JSON line: ``{"ok": true}`` or
``{"error": "DatasetError", "detail": <reason>}``). A process of its own rather than a
thread: the parse is pure Python, and in a thread of the console it would hold the GIL for
long stretches and stall the event loop, and with it the e-stop and the health check
(benchmarks/bench_estop.py runs 50 MB imports as one of its loads). The CLI has no event
loop to keep free and parses in its own process.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import re
import shutil
import sys
import tempfile
import uuid
from collections.abc import AsyncIterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hardware.dataset import Dataset
from hardware.errors import DatasetError
from server.api.schemas.common import NAME_PATTERN
from server.errors import ConflictError

if TYPE_CHECKING:  # the child imports only what the parse needs
    from server.db.tables import DatasetRow
    from server.registry import ModelRegistry

CHILD = (sys.executable, "-m", "server.dataset_import")
SPOOL_CHUNK_BYTES = 1 << 20
MAX_CSV_BYTES = 64 * 1024 * 1024
IMPORT_NICENESS = 10


# --------------------------------------------------------------------------- shared checks
def parse_columns(text: str) -> list[str]:
    """``"a, b,c"`` -> ``["a", "b", "c"]``."""
    return [c.strip() for c in text.split(",") if c.strip()]


def check_new_name(registry: ModelRegistry, name: str) -> str:
    """`name` as a new dataset's name: its characters, and not taken (ConflictError)."""
    if not 1 <= len(name) <= 120 or re.fullmatch(NAME_PATTERN, name) is None:
        raise DatasetError(f"dataset name {name!r} must be 1 to 120 letters, digits, '_', "
                           "'.' or '-', not starting with '.'")
    if registry.dataset_name_taken(name):
        raise ConflictError(f"a dataset named {name!r} exists already")
    return name


def check_size(n_bytes: int, max_bytes: int = MAX_CSV_BYTES) -> None:
    """The CSV's size (so far, while it streams) against the most accepted."""
    if n_bytes > max_bytes:
        raise DatasetError(f"the CSV is larger than {max_bytes} bytes, the most accepted")


def check_not_empty(n_bytes: int) -> None:
    if n_bytes == 0:
        raise DatasetError("the CSV is empty: send a header row and numbers")


def write_dataset_folder(csv_path: Path, out: Path, input_columns: Sequence[str],
                         state_columns: Sequence[str], source: str,
                         origin: str | None = None) -> None:
    """The one parse: the CSV at `csv_path` -> the dataset folder `out` (DatasetError
    naming the problem, and `origin`, the file's name where it was recorded: default the
    path)."""
    Dataset.import_csv(csv_path, input_columns, state_columns, source=source,
                       origin=origin).save(out)


def staged_folder(registry: ModelRegistry) -> Path:
    """Where an import writes before it is moved into place (hidden, never listed)."""
    return registry.datasets_dir / f".import-{uuid.uuid4().hex}"


# --------------------------------------------------------------------------- the CLI
def import_csv_file(registry: ModelRegistry, csv_path: Path, name: str,
                    input_columns: Sequence[str], state_columns: Sequence[str],
                    operator: str, source: str) -> DatasetRow:
    """Validate the CSV at `csv_path`, save it as dataset `name` and record it."""
    check_new_name(registry, name)
    if Path(csv_path).is_file():
        size = Path(csv_path).stat().st_size
        check_not_empty(size)
        check_size(size)
    staged = staged_folder(registry)
    try:
        write_dataset_folder(csv_path, staged, input_columns, state_columns, source)
        return registry.add_imported_dataset(staged, name, operator)
    finally:
        shutil.rmtree(staged, ignore_errors=True)  # gone once moved into place


# --------------------------------------------------------------------------- the API
async def import_csv_stream(chunks: AsyncIterator[bytes], out: Path, *, name: str,
                            input_columns: Sequence[str], state_columns: Sequence[str],
                            source: str, origin: str, max_bytes: int = MAX_CSV_BYTES) -> None:
    """Feed `chunks` (the CSV) to a child that writes the dataset folder `out`; `origin`
    (the uploaded file's name) is what the errors and the manifest's imported_from name.

    Raises DatasetError naming the problem: an empty or too large body, a malformed CSV.
    Nothing here blocks the event loop; on any failure the child is killed and `out` is
    left for the caller to remove.
    """
    process = await asyncio.create_subprocess_exec(
        *CHILD, "--out", str(out), "--name", name, "--inputs", ",".join(input_columns),
        "--states", ",".join(state_columns), "--source", source, "--origin", origin,
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE)
    try:
        check_not_empty(await _feed(process, chunks, max_bytes))
        stdout = await process.stdout.read()
        stderr = await process.stderr.read()
        await process.wait()
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    _raise_for(stdout, stderr, process.returncode)


async def _feed(process: asyncio.subprocess.Process, chunks: AsyncIterator[bytes],
                max_bytes: int) -> int:
    size = 0
    with contextlib.suppress(BrokenPipeError, ConnectionResetError):  # the child's answer
        async for chunk in chunks:                                    # says why it quit
            size += len(chunk)
            check_size(size, max_bytes)
            process.stdin.write(chunk)
            await process.stdin.drain()
        process.stdin.close()
    return size


def _raise_for(stdout: bytes, stderr: bytes, returncode: int | None) -> None:
    try:
        answer = json.loads(stdout.decode().strip().splitlines()[-1])
    except (IndexError, UnicodeDecodeError, json.JSONDecodeError):
        tail = stderr.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
        raise DatasetError(f"the import process failed (exit {returncode}): "
                           f"{tail[0]}") from None
    if not answer.get("ok"):
        raise DatasetError(answer.get("detail", "the import failed"))


def main(argv: Sequence[str] | None = None) -> int:
    """The child: stdin -> a spooled CSV -> the dataset folder --out; one JSON line out.

    It runs at a lower CPU priority (nice +10): on a machine with few cores a long parse
    should give way to the console, whose event loop answers the e-stop."""
    os.nice(IMPORT_NICENESS)
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--name", required=True)
    parser.add_argument("--inputs", required=True)
    parser.add_argument("--states", required=True)
    parser.add_argument("--source", required=True)
    parser.add_argument("--origin", required=True)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "upload.csv"
        with path.open("wb") as spool:
            shutil.copyfileobj(sys.stdin.buffer, spool, SPOOL_CHUNK_BYTES)
        try:
            write_dataset_folder(path, args.out, parse_columns(args.inputs),
                                 parse_columns(args.states), args.source, args.origin)
        except DatasetError as e:
            print(json.dumps({"error": "DatasetError", "detail": str(e)}))
            return 1
    print(json.dumps({"ok": True}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
