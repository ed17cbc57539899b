"""Imports run server -> controllers -> hardware, and only hardware's public face is used."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PUBLIC_HARDWARE = {
    "hardware",
    "hardware.session",
    "hardware.pose",
    "hardware.dataset",
    "hardware.limits",
    "hardware.errors",
    "hardware.collect",
    "hardware.version",
    "hardware.firmware.standalone",  # `catheter emulate`: the standalone rig program
    "hardware.rig_check",  # bring-up checks through the session, like collect
    "hardware.camera",  # calibration and frame sources, for `catheter calibrate`
}


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def package_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", package_files("hardware"), ids=str)
def test_hardware_imports_neither_controllers_nor_server(path: Path) -> None:
    bad = {m for m in imported_modules(path) if m.split(".")[0] in {"controllers", "server"}}
    assert not bad, f"{path} imports {bad}"


@pytest.mark.parametrize("path", package_files("controllers"), ids=str)
def test_controllers_never_import_server(path: Path) -> None:
    bad = {m for m in imported_modules(path) if m.split(".")[0] == "server"}
    assert not bad, f"{path} imports {bad}"


@pytest.mark.parametrize(
    "path", package_files("controllers") + package_files("server"), ids=str
)
def test_only_the_public_face_of_hardware_is_used(path: Path) -> None:
    bad = {
        m for m in imported_modules(path)
        if m.split(".")[0] == "hardware" and m not in PUBLIC_HARDWARE
    }
    assert not bad, f"{path} reaches into hardware internals: {bad}"


def test_the_checker_sees_a_violation(tmp_path: Path) -> None:
    sample = tmp_path / "sample.py"
    sample.write_text("from hardware.plant import SimulatedPlant\nimport server.app\n")
    assert imported_modules(sample) == {"hardware.plant", "server.app"}
