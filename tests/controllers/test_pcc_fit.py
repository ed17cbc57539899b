"""PCC on large data: the bending-sign search on a subsample, then one refinement."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.models import pcc
from controllers.models.pcc import PCCModel, chain_forward
from hardware.dataset import Dataset


def three_chamber_chain(n: int, seed: int) -> tuple[Dataset, np.ndarray, np.ndarray]:
    """(dataset, pressures, states) of a noisy 3-arc PCC chain with quadratic maps."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    q = rng.uniform(0, 60, size=(n, 3))
    qs = q / 60.0
    theta = np.column_stack([0.8 * qs[:, 0] + 0.3 * qs[:, 0] ** 2, -1.0 * qs[:, 1],
                             0.6 * qs[:, 2] - 0.2 * qs[:, 2] ** 2])
    tip, phi, _, _ = chain_forward(theta, 30.0 + 1.5 * qs, np.array([10.0, 5.0, 5.0, 4.0]))
    states = np.column_stack([tip, np.degrees(phi)]) + rng.normal(0, 0.05, size=(n, 3))
    ds = Dataset.from_arrays(np.zeros(n + 1), np.vstack([q, q[-1:]]),
                             np.vstack([np.zeros((1, 3)), states]),
                             ["p1_cmd_kpa", "p2_cmd_kpa", "p3_cmd_kpa"],
                             ["x_mm", "y_mm", "theta_deg"])
    return ds, q, states


def test_the_subsample_search_reaches_the_full_searchs_fit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pcc, "SEARCH_PAIRS", 150)  # small, for a quick test
    ds, q, states = three_chamber_chain(500, seed=3)
    runs: list[int] = []
    real = pcc.least_squares

    def recorded(fun, x0, **kwargs):
        runs.append(len(fun(x0)))
        return real(fun, x0, **kwargs)

    monkeypatch.setattr(pcc, "least_squares", recorded)
    quick = PCCModel().fit(ds)
    # 2^3 sign guesses on the subsample, then one run on all the pairs.
    assert runs == [3 * 150] * 8 + [3 * len(q)]
    runs.clear()
    monkeypatch.setattr(pcc, "SEARCH_PAIRS", 10 * len(q))
    full = PCCModel().fit(ds)
    assert runs == [3 * len(q)] * 8
    # The same fit, to a fraction of the 0.05 mm (deg) noise, and as close to the data.
    assert np.abs(quick.tip_state(q) - full.tip_state(q)).max() < 0.02
    rmse = [np.sqrt(np.mean((m.tip_state(q) - states) ** 2)) for m in (quick, full)]
    assert rmse[0] < 0.06 and rmse[0] <= 1.01 * rmse[1]
