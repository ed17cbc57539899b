"""Table I / Table II aggregates (shared by the reports and the dashboard)."""

from __future__ import annotations

import pytest

from controllers.metrics_tables import (
    MetricsInputError,
    format_table1,
    format_table2,
    table1_row,
    table2_row,
)


def test_table1_statistics_and_accuracies():
    row = table1_row("nnkm", [0.5, 1.5, 2.0, 4.0])
    assert row.n_trials == 4
    assert row.avg_mm == pytest.approx(2.0)
    assert row.std_mm == pytest.approx((2.25 + 0.25 + 0.0 + 4.0) ** 0.5 / 2.0)
    assert row.max_mm == 4.0
    assert row.acc_1_5_pct == 50.0  # 0.5 and 1.5 (inclusive)
    assert row.acc_3_5_pct == 75.0
    text = format_table1([row])
    assert "| nnkm | 4 | 2.00 |" in text and "50 %" in text


def test_table2_leaves_out_missing_orientations_and_times():
    row = table2_row("pcc", [2.0, 4.0], [4.0, None], [None, None])
    assert row.position_avg_mm == 3.0 and row.position_std_mm == 1.0
    assert row.orientation_avg_deg == 4.0 and row.orientation_std_deg == 0.0
    assert row.mean_time_s is None
    assert "| pcc | 2 | 3.00 | 1.00 | 4.00 | 0.00 | - |" in format_table2([row])


@pytest.mark.parametrize("errors", [[], [float("nan")], [-1.0]])
def test_bad_errors_are_refused(errors):
    with pytest.raises(MetricsInputError):
        table1_row("x", errors)
