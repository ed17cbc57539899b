"""`catheter train` and `catheter evaluate` end to end on a small synthetic dataset."""

from __future__ import annotations

import csv
import json

from controllers.training.synthetic import simulate_catheter
from server.cli import main


def test_train_then_evaluate_writes_artifacts_and_reports(tmp_path, capsys) -> None:
    data = simulate_catheter(n_trials=3, n_samples=120, seed=2).save(tmp_path / "ds")
    for kind in ("nink", "ssm", "mbkm"):
        assert main(["train", "--dataset", str(data), "--kind", kind, "--max-epochs", "2",
                     "--horizon", "5", "--out", str(tmp_path / "models")]) == 0
    report = json.loads((tmp_path / "models/nink/training_report.json").read_text())
    assert report["held_out_trials"] == [2]
    assert sum(h["phase"] == "joint" for h in report["history"]) == 2
    assert (tmp_path / "models/nink/training_curve.png").is_file()
    assert main(["evaluate", "--dataset", str(data), "--models", str(tmp_path / "models"),
                 "--out", str(tmp_path / "eval")]) == 0
    out = capsys.readouterr().out
    assert "R-step (R = 5)" in out and "ranking" in out
    with (tmp_path / "eval/metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["model"] for r in rows} == {"nink", "ssm", "mbkm"}
    assert len(rows) == 3 * 2 * 3


def test_evaluate_without_models_is_a_clear_error(tmp_path, capsys) -> None:
    data = simulate_catheter(n_trials=2, n_samples=40, seed=2).save(tmp_path / "ds")
    (tmp_path / "empty").mkdir()
    assert main(["evaluate", "--dataset", str(data), "--models", str(tmp_path / "empty"),
                 "--out", str(tmp_path / "eval")]) == 2
    assert "no model artifacts" in capsys.readouterr().err
    # A folder that is not an artifact is named in the error.
    assert main(["evaluate", "--dataset", str(data), "--models", str(tmp_path),
                 "--out", str(tmp_path / "eval")]) == 2
    assert "ds/manifest.json lacks" in capsys.readouterr().err
