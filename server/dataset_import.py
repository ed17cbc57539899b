"""Importing a CSV into a dataset folder in a child process, off the console's event loop.

``POST /datasets/import`` streams the request body into the stdin of
``python -m server.dataset_import``; the child spools it to a file, parses it
(:meth:`hardware.dataset.Dataset.import_csv`), writes the dataset folder and prints one
JSON line: ``{"ok": true}`` or ``{"error": "DatasetError", "detail": <reason>}``. A process
of its own rather than a thread: the parse is pure Python, and in a thread of this process
it would hold the GIL for long stretches and stall the event loop, and with it the e-stop
and the health check (benchmarks/bench_estop.py runs 50 MB imports as one of its loads).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import AsyncIterator, Sequence
from pathlib import Path

from hardware.dataset import Dataset
from hardware.errors import DatasetError

CHILD = (sys.executable, "-m", "server.dataset_import")
SPOOL_CHUNK_BYTES = 1 << 20
IMPORT_NICENESS = 10


async def import_csv_stream(chunks: AsyncIterator[bytes], out: Path, *, name: str,
                            input_columns: Sequence[str], state_columns: Sequence[str],
                            source: str, max_bytes: int) -> None:
    """Feed `chunks` (the CSV) to a child that writes the dataset folder `out`.

    Raises DatasetError naming the problem: an empty or too large body, a malformed CSV.
    Nothing here blocks the event loop; on any failure the child is killed and `out` is
    left for the caller to remove.
    """
    process = await asyncio.create_subprocess_exec(
        *CHILD, "--out", str(out), "--name", name, "--inputs", ",".join(input_columns),
        "--states", ",".join(state_columns), "--source", source,
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE)
    try:
        size = await _feed(process, chunks, max_bytes)
        if size == 0:
            raise DatasetError("the request body is empty: send the CSV as text/csv")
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
            if size > max_bytes:
                raise DatasetError(f"the CSV is larger than {max_bytes} bytes, the most "
                                   "accepted")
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


def _columns(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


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
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{args.name}.csv"
        with path.open("wb") as spool:
            shutil.copyfileobj(sys.stdin.buffer, spool, SPOOL_CHUNK_BYTES)
        try:
            dataset = Dataset.import_csv(path, _columns(args.inputs), _columns(args.states),
                                         source=args.source)
            dataset.save(args.out)
        except DatasetError as e:
            detail = str(e).replace(f"{tmp}/", "")  # the spool's folder means nothing
            print(json.dumps({"error": "DatasetError", "detail": detail}))
            return 1
    print(json.dumps({"ok": True}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
