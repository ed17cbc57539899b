"""A short collection through the session: shape, protocol, manifest, determinism, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hardware.collect import PROTOCOLS, CollectionProtocol, collect_dataset, decaying_dither
from hardware.dataset import Dataset
from hardware.plant import load_plant_config
from hardware.session import RigConfig, open_session
from server.cli import main as cli_main


def protocol(name: str, **fields) -> CollectionProtocol:
    return CollectionProtocol(**{**PROTOCOLS[name].model_dump(), **fields})


SHORT = protocol("paper", trial_sizes=(6, 5), settle_s=1.0)


def _collect(seed: int, plant_config: Path | None = None,
             chosen: CollectionProtocol = SHORT) -> Dataset:
    with open_session(RigConfig(seed=seed, plant_config_path=plant_config)) as session, \
            session.claim("test"):
        return collect_dataset(session, chosen, seed=seed)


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


def test_the_paper_protocol_draws_the_walk_it_drew_before_holds_existed(dataset) -> None:
    assert PROTOCOLS["paper"].hold_probability == 0.0
    assert dataset.inputs.tolist() == [[0, 8], [0, 11], [3, 7], [4, 7], [3, 0], [0, 2], [0, 0],
                                       [0, 9], [0, 4], [7, 4], [16, 6]]


def held_runs(inputs: np.ndarray, shortest: int) -> list[tuple[int, int]]:
    """(start, length) of every run of at least `shortest` identical input rows."""
    runs, start = [], 0
    for k in range(1, len(inputs) + 1):
        if k == len(inputs) or not np.array_equal(inputs[k], inputs[start]):
            if k - start >= shortest:
                runs.append((start, k - start))
            start = k
    return runs


def test_hold_segments_appear_in_the_collected_data() -> None:
    chosen = protocol("holds", trial_sizes=(80,), settle_s=1.0, hold_probability=0.1,
                      hold_samples=(5, 8))
    data = _collect(seed=4, chosen=chosen)
    u = data.inputs
    runs = held_runs(u, 6)  # a hold: its first sample plus 5 to 8 held ones
    assert len(runs) >= 2
    for start, length in runs:
        assert 6 <= length <= 9 + 1  # a walk step of 0 kPa may extend a hold by one
        assert not np.allclose(u[start], np.round(u[start]))  # drawn uniformly, not walked
    assert data.manifest["protocol"]["hold_probability"] == 0.1
    held = {k for start, length in runs for k in range(start, start + length)}
    # between holds (a hold cut short by the trial's end looks like neither), the walk
    walk = [k for k in range(1, runs[-1][0]) if k not in held and k - 1 not in held]
    assert np.abs(u[walk] - u[[k - 1 for k in walk]]).max() <= 10.0 + 1e-9
    # the catheter settles during a hold: its last images barely move
    x = data.states
    for start, length in runs:
        assert np.linalg.norm(x[start + length - 1, :2] - x[start + length - 2, :2]) < 0.3


def test_a_dithered_hold_is_approached_by_a_shrinking_alternation() -> None:
    chosen = protocol("dithered-holds", trial_sizes=(60,), settle_s=1.0, hold_probability=0.1,
                      hold_samples=(5, 5), dither_amplitude_kpa=8.0, dither_swings=5)
    u = _collect(seed=4, chosen=chosen).inputs
    start, _ = held_runs(u, 5)[0]
    final = u[start]
    swings = u[start - 4: start] - final
    limits = (0.0, 60.0)
    expected = decaying_dither(final, 8.0, 5, *limits)[:-1] - final
    np.testing.assert_allclose(swings, expected)


def test_a_dither_alternates_with_a_decaying_amplitude_and_ends_on_its_pressure() -> None:
    rows = decaying_dither(np.array([30.0, 5.0]), 9.0, 4, 0.0, 60.0)
    np.testing.assert_allclose(rows[:, 0], [39.0, 24.0, 33.0, 30.0])
    np.testing.assert_allclose(rows[:, 1], [14.0, 0.0, 8.0, 5.0])  # clipped at 0 kPa
    assert np.array_equal(decaying_dither(np.array([1.0]), 5.0, 1, 0.0, 60.0), [[1.0]])


def test_a_collection_ends_with_zero_targets_not_a_vent() -> None:
    """Even a protocol whose walk never goes below 5 kPa ends at zero, unlatched."""
    with open_session(RigConfig(seed=3)) as session, session.claim("test"):
        collect_dataset(session, SHORT.model_copy(update={"pressure_min_kpa": 5.0}), seed=3)
        status = session.status()
    assert status.commanded_kpa == (0.0, 0.0) and not status.estop_latched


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


def test_named_trial_sets_and_counts_give_the_trial_sizes() -> None:
    from hardware.collect import trial_sizes_of
    from hardware.errors import ConfigError

    assert trial_sizes_of("paper") == CollectionProtocol().trial_sizes
    long = trial_sizes_of("paper3x")
    assert len(long) == 15 and sum(long) == 7586 and long[-1] == 586
    assert trial_sizes_of("60, 60,80") == (60, 60, 80)
    with pytest.raises(ConfigError, match="paper3x"):
        trial_sizes_of("long")
    with pytest.raises(ConfigError, match="at least one"):
        trial_sizes_of(" , ")

