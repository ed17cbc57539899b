"""Both firmwares behind one adapter (rigs.py): the emulator on a pty in real time, and the
firmware in simavr, built once per session, one fresh board per test.

The firmware in simavr skips, naming the missing packages, only when the AVR toolchain or
simavr is absent; CI installs them (.ci/run). The emulator's side always runs."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hardware.simavr import LineLink, build, missing_toolchain
from tests.firmware.rigs import RIG_KINDS, EmulatorRig, Rig, UnoRig


@pytest.fixture(scope="session")
def firmware_build() -> tuple[Path, Path]:
    reason = missing_toolchain()
    if reason:
        pytest.skip(f"the firmware in simavr needs {reason}")
    return build()


def start_rig(request: pytest.FixtureRequest, kind: str, directory: Path, **options) -> Rig:
    """A running rig of `kind`; options (stage, seed) go to the adapter."""
    if kind == "uno":
        directory.mkdir(parents=True, exist_ok=True)
        return UnoRig(request.getfixturevalue("firmware_build"), directory, **options)
    return EmulatorRig(**options)


@pytest.fixture(params=RIG_KINDS)
def rig_kind(request: pytest.FixtureRequest) -> str:
    """Each test that uses a rig runs once on the emulator, once on the Uno."""
    return request.param


@pytest.fixture
def make_rig(request: pytest.FixtureRequest, rig_kind: str,
             tmp_path: Path) -> Iterator[Callable[..., Rig]]:
    """Starts rigs of this test's kind (options: stage, seed); all stop after the test."""
    running: list[Rig] = []

    def make(**options) -> Rig:
        running.append(start_rig(request, rig_kind, tmp_path / str(len(running)), **options))
        return running[-1]

    yield make
    for started in running:
        started.stop()


@pytest.fixture
def rig(make_rig: Callable[..., Rig]) -> Rig:
    """A fresh rig with the default plant and stage (the carriage on the home switch)."""
    return make_rig()


@pytest.fixture
def link(rig: Rig) -> Iterator[LineLink]:
    line_link = rig.link()
    yield line_link
    line_link.close()


@pytest.fixture(scope="module", params=RIG_KINDS)
def shared_rig(request: pytest.FixtureRequest,
               tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """One rig of each kind for a module of tests that change nothing lasting (refused
    requests, reads, framing errors): it saves a start per test."""
    running = start_rig(request, request.param, tmp_path_factory.mktemp("rig"))
    yield running
    running.stop()


@pytest.fixture(scope="module")
def shared_link(shared_rig: Rig) -> Iterator[LineLink]:
    line_link = shared_rig.link()
    yield line_link
    line_link.close()


@pytest.fixture
def uno(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[UnoRig]:
    """The firmware in simavr alone, for what only the real firmware has (a hang, a broken
    switch, the loop pin)."""
    running = start_rig(request, "uno", tmp_path)
    assert isinstance(running, UnoRig)
    yield running
    running.stop()


@pytest.fixture
def both_rigs(firmware_build: tuple[Path, Path], tmp_path: Path) -> Iterator[tuple[Rig, Rig]]:
    """A fresh emulator and a fresh Uno, for the slow scenarios run on both at once
    (rigs.on_both)."""
    rigs = (EmulatorRig(), UnoRig(firmware_build, tmp_path))
    yield rigs
    for running in rigs:
        running.stop()
