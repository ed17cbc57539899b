"""The selection sweep: every (training, control, method) row, on the same target pressures
(their settled tips differ by the rig's hysteresis history, a few tenths of a mm)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controllers.experiments.sweep import main
from hardware.collect import CollectionProtocol, collect_dataset
from hardware.session import RigConfig, open_session


@pytest.mark.slow
def test_the_sweep_runs_each_variant_on_the_dataset_rig_and_the_same_targets(tmp_path: Path
                                                                             ) -> None:
    with open_session(RigConfig(seed=12)) as session, session.claim("test"):
        data = collect_dataset(session, CollectionProtocol(trial_sizes=(60, 60, 60)), seed=12)
    folder = data.save(tmp_path / "data")
    out = tmp_path / "sweep.json"
    assert main(["--datasets", str(folder), "--train", "d0,d1", "--control", "lift,eq",
                 "--methods", "ssm", "--targets", "2", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["train"], r["control"]) for r in rows] == [
        ("d0", "lift"), ("d0", "eq"), ("d1", "lift"), ("d1", "eq")]
    assert all(r["seed"] == 12 and np.isfinite(r["avg_mm"]) for r in rows)
    targets = {name: [[float(v) for v in line.split(",")[6:8]] for line in
                      (tmp_path / "sweep" / name / "attempts.csv").read_text().splitlines()[1:]]
               for name in ("d0-lift", "d1-eq")}
    np.testing.assert_allclose(targets["d0-lift"], targets["d1-eq"], atol=0.5)


def test_every_training_variant_is_a_valid_fast_config_with_its_named_budget() -> None:
    from controllers.experiments.sweep import TRAIN_VARIANTS
    from controllers.training.config import PRESETS, resolve_config

    configs = {name: resolve_config("fast", **o) for name, o in TRAIN_VARIANTS.items()}
    assert configs["d2"].max_updates == PRESETS["fast"].max_updates == 1200
    assert configs["d2-u2400"].max_updates == 2400
    assert configs["d2-u3600"].max_updates == 3600
    assert configs["d2-r40"].horizon == 40
    # an epoch budget clears the preset's update budget
    assert configs["d2-e60"].max_updates is None and configs["d2-e60"].max_epochs == 60
    assert all(c.delays == 2 for n, c in configs.items() if n.startswith("d2"))


def test_an_ensemble_variant_names_its_size() -> None:
    from controllers.experiments.sweep import TRAIN_VARIANTS, ensemble_size

    assert ensemble_size("d2-ens3") == 3 and "d2-ens3" in TRAIN_VARIANTS
    assert ensemble_size("d2") == ensemble_size("d2-u2400") == 1
