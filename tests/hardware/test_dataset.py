"""Datasets: CSV + manifest round trip, trial splits, snapshot pairs and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hardware.dataset import Dataset
from hardware.errors import DatasetError


def small_dataset() -> Dataset:
    trials = np.repeat([0, 1, 2], 4)
    inputs = np.arange(24, dtype=float).reshape(12, 2) * 0.5
    states = np.column_stack([np.arange(12) * 1.25, -np.arange(12) / 3.0, np.arange(12) % 5])
    return Dataset.from_arrays(trials, inputs, states, ("p1_kpa", "p2_kpa"),
                               ("x_mm", "y_mm", "theta_deg"), manifest={"seed": 7})


def test_save_load_round_trip_is_exact(tmp_path):
    ds = small_dataset()
    loaded = Dataset.load(ds.save(tmp_path / "d"))
    np.testing.assert_array_equal(loaded.table, ds.table)
    assert loaded.input_columns == ds.input_columns
    assert loaded.manifest["seed"] == 7
    assert loaded.manifest["trial_sizes"] == {"0": 4, "1": 4, "2": 4}
    assert loaded.content_hash() == ds.content_hash()


def test_snapshot_pairs_never_cross_trials():
    X, U, Xn = small_dataset().snapshot_pairs()
    assert X.shape == (9, 3) and U.shape == (9, 2) and Xn.shape == (9, 3)
    # inside a trial the next state is one row later: x_mm grows by 1.25 exactly
    np.testing.assert_allclose(Xn[:, 0] - X[:, 0], 1.25)


def test_split_by_trial_holds_out_the_last_trial():
    train, held = small_dataset().split_by_trial()
    assert train.trial_ids() == [0, 1] and held.trial_ids() == [2]
    with pytest.raises(DatasetError, match="not in the dataset"):
        small_dataset().split_by_trial([9])


def test_edited_csv_fails_the_content_hash(tmp_path):
    folder = small_dataset().save(tmp_path / "d")
    csv = folder / "samples.csv"
    csv.write_text(csv.read_text().replace("1.25", "1.5", 1))
    with pytest.raises(DatasetError, match="content hash"):
        Dataset.load(folder)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("trial,u,x\n0,1,abc\n", "line 2, column 'x': 'abc' is not a number"),
        ("trial,u,x\n0,1\n", "line 2: 2 fields"),
        ("trial,u,x\n", "no samples"),
        ("trial,u,x\n0,1,nan\n", "non-finite value in row 1, column 'x'"),
        ("trial,u\n0,1\n", r"state columns \['x'\] are not in the CSV header"),
    ],
)
def test_bad_csv_names_the_problem(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DatasetError, match=message):
        Dataset.import_csv(path, ["u"], ["x"])


def test_import_any_number_of_inputs_and_states(tmp_path):
    path = tmp_path / "arm.csv"
    path.write_text("trial,a_kpa,b_kpa,c_kpa,x_mm,y_mm\n0,1,2,3,4,5\n0,2,3,4,5,6\n")
    ds = Dataset.import_csv(path, ["a_kpa", "b_kpa", "c_kpa"], ["x_mm", "y_mm"])
    assert (ds.n_input, ds.n_state) == (3, 2)
    assert ds.manifest["imported_from"] == str(path)


def test_broken_manifest_is_a_clear_error(tmp_path):
    folder = small_dataset().save(tmp_path / "d")
    (folder / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        Dataset.load(folder)
    (folder / "manifest.json").write_text(json.dumps({"state_columns": ["x_mm"]}))
    with pytest.raises(DatasetError, match="has no 'input_columns'"):
        Dataset.load(folder)
