"""The proof on real processes: two `catheter serve` consoles with two simulated rigs write
trials to one PostgreSQL store at once, under readers, SSE streams and posters (the quick mix
of benchmarks/bench_multirig.py; `python -m benchmarks multirig` runs the long one). Nothing
is lost or interleaved: every accepted job made exactly one trial of its own rig, each trial's
samples are numbered 0..n-1 in time order and match its job's target, and every stream of a
console saw the same events of that console's jobs, one per stored sample."""

from __future__ import annotations

import pytest

from benchmarks.bench_multirig import QUICK, RIGS, run


@pytest.mark.slow
@pytest.mark.postgres
def test_two_consoles_write_trials_to_one_postgres_store_at_once(postgres_cluster):
    url = postgres_cluster.create_database("multirig")
    try:
        report = run(QUICK, url)
    finally:
        postgres_cluster.drop_database(url)
    assert report.problems == [], report.lines()
    assert report.errors == [], report.errors[:5]
    for rig in RIGS:  # both rigs ran trials during the load, not only during the warm-up
        assert report.load_samples[rig] > 0, report.lines()
        assert report.trials[rig] == report.jobs[rig]
    assert report.max_state_gap_s > 0.0  # the streams ran throughout
