"""`catheter rig-check --serial-port <the harness's pty>`: the bring-up check on the Uno
firmware in simavr, a rig without camera (issue 15 §4). The camera's rows read "skipped",
every other row measured the board (the chambers' steps, the hold, the stage, the vent)
and its report names the firmware; the board ends at zero pressure with the vent test's
latch cleared.

The verdicts of the timed rows (rise time, serial round trip, vent time) are wall time on a
shared host and are not asserted; the accuracy figures are."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from server.cli import main
from tests.firmware.rigs import UnoRig

pytestmark = pytest.mark.slow  # about 40 s: the checks run on the board's real-time clock


def test_rig_check_runs_on_the_emulated_board_with_the_camera_rows_skipped(
        uno: UnoRig, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "report"
    code = main(["rig-check", "--serial-port", uno.port, "--out", str(out)])
    printed = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    rows = {row["check"]: row for row in report["rows"]}
    assert code == (0 if report["passed"] else 1)
    assert "| camera: frame, marker, jitter | skipped | no camera |" in printed

    assert list(rows) == ["serial round trip", "camera: frame, marker, jitter",
                          "pressure step, chamber 1", "pressure step, chamber 2",
                          "leak over 10 s", "stage: homing, travel, backlash", "vent"]
    assert rows["camera: frame, marker, jitter"]["status"] == "skipped"
    stage = rows["stage: homing, travel, backlash"]
    assert "backlash skipped (no camera)" in stage["figure"]
    assert "backlash_mm" not in stage["values"]
    assert stage["values"]["position_error_mm"] <= report["config"]["max_stage_error_mm"]
    for chamber in (1, 2):  # the firmware's pressure loop, measured through its PREAD
        step = rows[f"pressure step, chamber {chamber}"]["values"]
        assert step["steady_error_kpa"] <= report["config"]["max_steady_error_kpa"]
        assert step["overshoot_pct"] <= report["config"]["max_overshoot_pct"]
        assert 0.0 < step["rise_s"] < report["config"]["step_window_s"]
    assert rows["leak over 10 s"]["status"] == "pass"
    assert "e-stop latched" in rows["vent"]["figure"]  # the firmware's VENT latched
    assert rows["vent"]["values"]["to_kpa"] <= report["config"]["vent_below_kpa"]
    assert rows["serial round trip"]["values"]["median_ms"] > 0.0

    provenance = report["provenance"]
    assert provenance["backend"] == "serial" and provenance["serial_port"] == uno.port
    assert provenance["firmware_version"].startswith(uno.firmware_id_prefix)
    assert provenance["camera_source"] is None
    assert (out / "steps.png").stat().st_size > 0
    assert "camera: frame, marker, jitter | skipped" in (out / "report.md").read_text()

    assert report["latch"] == "cleared after the vent test; zero pressure targets sent"
    assert max(uno.true_pressures_kpa()) < 1.0 and uno.valves_open() == (False, False)
