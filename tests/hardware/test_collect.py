"""A short collection through the session: shape, protocol, manifest, determinism, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hardware.collect import CollectionProtocol, collect_dataset
from hardware.dataset import Dataset
from hardware.plant import load_plant_config
from hardware.session import RigConfig, open_session
from server.cli import main as cli_main

SHORT = CollectionProtocol(trial_sizes=(6, 5), settle_s=1.0)


def _collect(seed: int, plant_config: Path | None = None) -> Dataset:
    with open_session(RigConfig(seed=seed, plant_config_path=plant_config)) as session:
        return collect_dataset(session, SHORT, seed=seed)


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    return _collect(seed=5)


def test_shape_and_columns(dataset: Dataset) -> None:
    assert dataset.n_samples == 11
    assert list(dataset.trial_ids()) == [0, 1]
    assert dataset.input_columns == ("p1_cmd_kpa", "p2_cmd_kpa")
    assert dataset.state_columns == ("x_mm", "y_mm", "theta_deg")
    assert np.all(np.isfinite(dataset.table))


def test_inputs_follow_the_random_walk_protocol(dataset: Dataset) -> None:
    for trial in dataset.trial_ids():
        u = dataset.select_trials([trial]).inputs
        steps = np.abs(np.diff(u, axis=0))
        assert np.all(steps <= 10.0 + 1e-9)
        assert np.allclose(steps, np.round(steps))
        assert np.all((u >= 0.0) & (u <= 60.0))
    times = dataset.column("time_s")
    np.testing.assert_allclose(np.diff(times[:6]), 0.5, atol=0.02)


def test_manifest_records_provenance(dataset: Dataset) -> None:
    m = dataset.manifest
    assert m["seed"] == 5
    assert m["protocol"]["trial_sizes"] == [6, 5]
    assert m["rig"]["backend"] == "simulated"
    assert m["rig"]["plant_config_hash"]
    assert m["software_version"]


def test_same_seed_same_data_other_seed_other_data(dataset: Dataset) -> None:
    again = _collect(seed=5)
    np.testing.assert_array_equal(again.table, dataset.table)
    other = _collect(seed=6)
    assert not np.array_equal(other.table, dataset.table)


def test_cli_collects_with_a_plant_config(tmp_path: Path, capsys) -> None:
    example = Path(__file__).parents[2] / "docs" / "examples" / "plant-config.json"
    out = tmp_path / "ds"
    rc = cli_main(["collect", "--out", str(out), "--trials", "4,3",
                   "--plant-config", str(example), "--seed", "2"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert str(out.resolve()) in printed
    loaded = Dataset.load(out)
    assert loaded.n_samples == 7
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["rig"]["plant_config_hash"] == load_plant_config(example).config_hash()
