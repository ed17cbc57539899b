"""A dataset runs only on the rig it was recorded on: bench seed and plant config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers.experiments import RigMismatchError, check_same_rig, dataset_bench_seed
from hardware.collect import CollectionProtocol, collect_dataset
from hardware.dataset import Dataset
from hardware.session import RigConfig, open_session
from server.cli import main

RIG = {"backend": "simulated", "seed": 0, "plant_config_hash": "a" * 64}


def dataset_on(rig: dict | None) -> Dataset:
    manifest = {} if rig is None else {"rig": rig}
    return Dataset.from_arrays(np.zeros(4), np.zeros((4, 2)), np.zeros((4, 2)),
                               ("p1", "p2"), ("x_mm", "y_mm"), manifest=manifest)


def test_the_same_rig_passes() -> None:
    check_same_rig(dataset_on(RIG), {**RIG, "firmware_version": "x"})
    assert dataset_bench_seed(dataset_on(RIG)) == 0


@pytest.mark.parametrize(("field", "value"), [("seed", 5), ("plant_config_hash", "b" * 64),
                                              ("backend", "serial")])
def test_another_bench_seed_or_plant_is_refused_naming_the_field(field, value) -> None:
    with pytest.raises(RigMismatchError, match=f"{field}: dataset .* session {value!r}"):
        check_same_rig(dataset_on(RIG), {**RIG, field: value}, "dataset d")


def test_data_without_a_recorded_rig_cannot_be_checked_and_passes() -> None:
    check_same_rig(dataset_on(None), RIG)
    assert dataset_bench_seed(dataset_on(None)) is None


@pytest.fixture(scope="module")
def seed3_dataset(tmp_path_factory) -> Path:
    with open_session(RigConfig(seed=3)) as session, session.claim("test"):
        dataset = collect_dataset(session, CollectionProtocol(trial_sizes=(20, 20, 20)), seed=3)
    return dataset.save(tmp_path_factory.mktemp("seed3") / "data")


def test_the_experiment_command_refuses_another_bench_seed(seed3_dataset: Path, tmp_path,
                                                           capsys) -> None:
    code = main(["experiment", "exp1", "--dataset", str(seed3_dataset), "--methods", "ssm",
                 "--bench-seed", "5", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert "seed: dataset 3, session 5" in err and "another rig" in err
    assert not (tmp_path / "report.md").exists()


def test_the_experiment_command_refuses_another_plant(seed3_dataset: Path, tmp_path,
                                                      capsys) -> None:
    example = Path(__file__).resolve().parents[2] / "docs" / "examples" / "plant-config.json"
    code = main(["experiment", "exp1", "--dataset", str(seed3_dataset), "--methods", "ssm",
                 "--plant-config", str(example), "--out", str(tmp_path)])
    assert code == 2
    assert "plant_config_hash: dataset" in capsys.readouterr().err
