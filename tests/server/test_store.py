"""The store's repository functions on SQLite and on PostgreSQL: what each backend must keep
the same (UTC times, JSON, 64-bit seeds, NULLs last, one sample per sequence number, foreign
keys and cascades) and the rig each session works for."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from server_fakes import BOTH_STORES
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError, StatementError

from server.db import catalog, migrate
from server.db import jobs as job_store
from server.db import trials as trial_store
from server.db.engine import Database
from server.db.rigs import rig_counts
from server.db.tables import TrialSampleRow
from server.errors import ConflictError

pytestmark = BOTH_STORES


@pytest.fixture
def stores(tmp_path: Path, database_url: str | None) -> Iterator[dict[str, Database]]:
    """The same migrated store as seen by the consoles of rig-a and rig-b."""
    url = database_url or f"sqlite:///{tmp_path / 'console.db'}"
    dbs = {rig: Database.from_url(url, rig_id=rig) for rig in ("rig-a", "rig-b")}
    migrate.upgrade(dbs["rig-a"].engine, rig_id="rig-a")
    yield dbs
    for db in dbs.values():
        db.dispose()


def new_trial(db: Database, **fields) -> int:
    values = dict(controller="ssm", target_x_mm=60.0, target_y_mm=0.0, imaging_budget=0,
                  stage_offset_mm=0.0, steps=4, software_version="0", operator="op",
                  provenance={"rig": {"backend": "fake"}, "faults": []})
    with db.session() as s:
        return trial_store.create_trial(s, **{**values, **fields}).id


def new_model(db: Database, name: str, **fields) -> int:
    values = dict(kind="ssm", dataset_id=None, path=f"models/{name}", model_hash="a" * 64,
                  seed=0, preset="fast", state_columns=["x_mm"], metrics={}, manifest={},
                  is_active=False, software_version="0", operator="op")
    with db.session() as s:
        return catalog.add_model(s, name=name, **{**values, **fields}).id


def test_rows_keep_utc_times_json_and_64_bit_seeds(stores):
    db = stores["rig-a"]
    started = datetime(2026, 12, 17, 9, 30, 15, 123456, tzinfo=UTC)
    trial = new_trial(db, seed=2**63 - 1, started_at=started,
                      provenance={"rig": {"backend": "fake", "seed": 3}, "faults": [],
                                  "note": "Zoë, 操作员"})
    with db.session() as s:
        row = trial_store.get_trial(s, trial)
    assert row.started_at == started and row.started_at.tzinfo is UTC
    assert row.seed == 2**63 - 1 and row.rig_id == "rig-a"
    assert row.provenance["note"] == "Zoë, 操作员" and row.provenance["rig"]["seed"] == 3
    with pytest.raises(StatementError, match="naive"), db.session() as s:
        trial_store.create_trial(s, controller="ssm", target_x_mm=0, target_y_mm=0,
                                 imaging_budget=0, stage_offset_mm=0, steps=1,
                                 software_version="0", operator="op", provenance={},
                                 started_at=datetime(2026, 1, 1))


def test_samples_are_unique_per_sequence_number_and_go_with_their_trial(stores):
    db = stores["rig-a"]
    trial = new_trial(db)
    with db.session() as s:
        for seq in range(3):
            trial_store.add_sample(s, trial, seq, time_s=0.5 * seq, phase="execute",
                                   commanded_kpa=[1.0, 2.0])
    with pytest.raises(IntegrityError), db.session() as s:
        trial_store.add_sample(s, trial, 1, time_s=9.0, phase="execute", commanded_kpa=[])
    with pytest.raises(IntegrityError), db.session() as s:  # foreign keys hold on both
        trial_store.add_sample(s, trial + 99, 0, time_s=0.0, phase="execute", commanded_kpa=[])
    with db.session() as s:
        full = trial_store.get_trial(s, trial, with_samples=True)
        assert [x.seq for x in full.samples] == [0, 1, 2]
        assert full.samples[2].commanded_kpa == [1.0, 2.0]
        s.delete(full)
    with db.session() as s:  # the samples went with their trial
        assert s.scalar(select(func.count()).select_from(TrialSampleRow)) == 0


def test_sorts_put_nulls_last_both_ways_and_filters_combine(stores):
    db = stores["rig-a"]
    now = datetime.now(UTC)
    ids = [new_trial(db, position_error_mm=e, started_at=now - timedelta(minutes=k))
           for k, e in enumerate((2.0, None, 1.0))]
    ids.append(new_trial(stores["rig-b"], position_error_mm=0.5))
    with db.session() as s:
        def order(sort: str, **where) -> list[int]:
            rows, _ = trial_store.list_trials(s, trial_store.TrialFilter(**where), 0, 10,
                                              trial_store.TrialSort.parse(sort))
            return [r.id for r in rows]

        assert order("position_error_mm") == [ids[3], ids[2], ids[0], ids[1]]
        assert order("-position_error_mm") == [ids[0], ids[2], ids[3], ids[1]]
        assert order("position_error_mm", rig="rig-a") == [ids[2], ids[0], ids[1]]
        assert order("id", rig="rig-b") == [ids[3]]
        assert order("id", rig="rig-a", since=now - timedelta(seconds=30)) == [ids[0]]


def test_each_session_stamps_and_scopes_by_its_rig(stores):
    a, b = stores["rig-a"], stores["rig-b"]
    with a.session() as s:
        job_a = job_store.create_job(s, "trial", {"model_id": 1}, "op").id
    with b.session() as s:
        job_b = job_store.create_job(s, "trial", {}, "op").id
        job_store.mark_running(s, job_b)
        assert [j.id for j in job_store.unfinished_jobs(s)] == [job_a, job_b]  # all rigs'
        rows, total = job_store.list_jobs(s, rig="rig-a")
        assert total == 1 and rows[0].rig_id == "rig-a"
        with pytest.raises(ConflictError, match="belongs to rig 'rig-a'"):
            job_store.refuse_another_rigs_job(s, job_a)
        job_store.refuse_another_rigs_job(s, job_b)
    trial_b = new_trial(b, job_id=job_b)
    with a.session() as s:
        assert job_store.interrupt_unfinished(s) == 1  # rig-a's queued job only
    with b.session() as s:
        assert job_store.get_job(s, job_a).state == "interrupted"
        assert job_store.get_job(s, job_b).state == "running"
        assert trial_store.get_trial(s, trial_b).status == "running"
        assert trial_store.latest_finished(s) is None
    with a.session() as s:
        assert rig_counts(s) == [("rig-a", 1, 0), ("rig-b", 1, 1)]


def test_one_active_model_per_kind_and_rig(stores):
    a, b = stores["rig-a"], stores["rig-b"]
    first_a, second_a = new_model(a, "a1"), new_model(a, "a2")
    only_b = new_model(b, "b1")
    with a.session() as s:
        catalog.activate_model(s, first_a)
    with b.session() as s:
        catalog.activate_model(s, only_b)
        with pytest.raises(ConflictError, match="rig 'rig-a'"):
            catalog.activate_model(s, second_a)
        assert catalog.active_model(s, "ssm").id == only_b
    with a.session() as s:
        catalog.activate_model(s, second_a)
        assert catalog.active_model(s, "ssm").id == second_a
        assert [m.id for m in catalog.list_models(s, "ssm", rig="rig-b")] == [only_b]
        assert catalog.get_model(s, only_b).is_active  # rig-b's choice is its own
    with pytest.raises(ConflictError, match="exists already"):  # names span the rigs
        new_model(b, "a1")
