"""The firmware in simavr: built once per session, one fresh harness per test.

Everything here skips, naming the missing packages, only when the AVR toolchain or simavr is
absent; CI installs them (.ci/run)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from hardware.simavr import LineLink, SimulatedUno, build, missing_toolchain


@pytest.fixture(scope="session")
def firmware_build() -> tuple[Path, Path]:
    reason = missing_toolchain()
    if reason:
        pytest.skip(f"the firmware in simavr needs {reason}")
    return build()


@pytest.fixture
def board(firmware_build: tuple[Path, Path], tmp_path: Path) -> Iterator[SimulatedUno]:
    elf, harness = firmware_build
    uno = SimulatedUno(elf, harness, pty_file=tmp_path / "uno.pty")
    uno.start()
    yield uno
    uno.stop()


@pytest.fixture
def link(board: SimulatedUno) -> Iterator[LineLink]:
    assert board.port is not None
    line_link = LineLink(board.port)
    yield line_link
    line_link.close()
