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


def started(firmware_build: tuple[Path, Path], directory: Path) -> SimulatedUno:
    elf, harness = firmware_build
    uno = SimulatedUno(elf, harness, pty_file=directory / "uno.pty")
    uno.start()
    return uno


def opened(board: SimulatedUno) -> LineLink:
    assert board.port is not None
    return LineLink(board.port)


@pytest.fixture
def board(firmware_build: tuple[Path, Path], tmp_path: Path) -> Iterator[SimulatedUno]:
    uno = started(firmware_build, tmp_path)
    yield uno
    uno.stop()


@pytest.fixture
def link(board: SimulatedUno) -> Iterator[LineLink]:
    line_link = opened(board)
    yield line_link
    line_link.close()


@pytest.fixture(scope="module")
def shared_link(firmware_build: tuple[Path, Path],
                tmp_path_factory: pytest.TempPathFactory) -> Iterator[LineLink]:
    """One board for a module of tests that change nothing lasting (refused requests,
    reads, framing errors): it saves a harness start per test."""
    uno = started(firmware_build, tmp_path_factory.mktemp("uno"))
    line_link = opened(uno)
    yield line_link
    line_link.close()
    uno.stop()
