"""Several rigs, one store: two consoles (in one process, on fake rigs) share a database and
an artifact folder; each stamps its rows with its rig, recovers, activates and cancels only
its own, and the lists filter by rig. On SQLite and on PostgreSQL; the first start on a
shared server store on PostgreSQL only (an embedded store keeps the plain default names)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from server_fakes import BOTH_STORES, Console, FakeToolkit, running_console

from server.db import jobs as job_store
from server.db import trials as trial_store
from server.db.engine import Database
from server.errors import ConflictError

API = "/api/v1"
RIGS = ("rig-a", "rig-b")


def shared_url(tmp_path: Path, database_url: str | None) -> str:
    return database_url or f"sqlite:///{tmp_path / 'shared.db'}"


@contextmanager
def consoles(tmp_path: Path, url: str, fakes: dict[str, FakeToolkit] | None = None,
             **overrides) -> Iterator[dict[str, Console]]:
    """A console per rig on the store `url`, with one shared artifact folder."""
    fakes = fakes or {}
    with ExitStack() as stack:
        yield {rig: stack.enter_context(running_console(
            tmp_path / rig, fakes=fakes.get(rig), database_url=url, rig_id=rig,
            artifact_dir=tmp_path / "shared-artifacts", **overrides)) for rig in RIGS}


def prepared(console: Console) -> tuple[int, int]:
    """Collect a dataset and train an active SSM model on `console`'s rig."""
    dataset_id = console.collect()
    return dataset_id, console.train(dataset_id)


@BOTH_STORES
def test_each_rig_stamps_its_rows_and_the_lists_filter_by_rig(tmp_path, database_url):
    with consoles(tmp_path, shared_url(tmp_path, database_url)) as rigs:
        made = {rig: prepared(console) for rig, console in rigs.items()}
        trial_jobs = {rig: console.wait_job(console.submit()) for rig, console in rigs.items()}
        a = rigs["rig-a"].client
        for rig, (dataset_id, model_id) in made.items():
            assert a.get(f"{API}/datasets/{dataset_id}").json()["rig_id"] == rig
            assert a.get(f"{API}/models/{model_id}").json()["rig_id"] == rig
            assert trial_jobs[rig]["state"] == "succeeded" and trial_jobs[rig]["rig_id"] == rig
            trials = a.get(f"{API}/trials", params={"rig": rig}).json()
            assert trials["total"] == 1 and trials["items"][0]["rig_id"] == rig
            assert trials["items"][0]["job_id"] == trial_jobs[rig]["id"]
            jobs = a.get(f"{API}/jobs", params={"rig": rig}).json()
            assert jobs["total"] == 3 and {j["rig_id"] for j in jobs["items"]} == {rig}
        assert a.get(f"{API}/trials").json()["total"] == 2  # unfiltered: every rig's
        for rig in RIGS:  # the summary of one rig's trials (rigs are different catheters)
            table = a.get(f"{API}/summary/table1", params={"experiment": "", "rig": rig}).json()
            assert [(row["controller"], row["n_trials"]) for row in table] == [("ssm", 1)]
            counted = a.get(f"{API}/summary/interactive", params={"rig": rig}).json()
            assert [(row["controller"], row["n_trials"]) for row in counted] == [("ssm", 1)]
        every = a.get(f"{API}/summary/interactive").json()  # each rig's model, one row each
        assert sorted(row["model_id"] for row in every) == sorted(m for _, m in made.values())
        assert a.get(f"{API}/trials", params={"rig": "rig-c"}).json()["total"] == 0
        assert a.get(f"{API}/trials", params={"rig": "no/such"}).status_code == 422
        exported = a.get(f"{API}/trials/export.csv", params={"rig": "rig-b"}).text
        assert exported.count("rig-b") == 1 and "rig-a" not in exported
        for rig, console in rigs.items():
            assert console.client.get(f"{API}/health").json()["rig_id"] == rig
            listed = console.client.get(f"{API}/rigs").json()
            assert [(r["rig_id"], r["this_console"], r["jobs"], r["trials"])
                    for r in listed] == [(r, r == rig, 3, 1) for r in RIGS]
        # Each rig's artifacts resolve through the shared folder, whoever asks.
        registry = rigs["rig-a"].state.registry
        folder = registry.artifact_path(registry.get_dataset(made["rig-b"][0]))
        assert folder.is_relative_to(tmp_path / "shared-artifacts")
        assert not Path(registry.get_dataset(made["rig-b"][0]).path).is_absolute()


@BOTH_STORES
def test_active_models_and_the_workspace_are_chosen_per_rig(tmp_path, database_url):
    with consoles(tmp_path, shared_url(tmp_path, database_url)) as rigs:
        made = {rig: prepared(console) for rig, console in rigs.items()}
        for rig, console in rigs.items():
            dataset_id, model_id = made[rig]
            controllers = {c["name"]: c for c in console.client.get(f"{API}/controllers").json()}
            assert controllers["ssm"]["active_model_id"] == model_id  # both are active
            assert console.wait_job(console.submit())["params"]["model_id"] == model_id
            assert console.state.registry.scene_model().id == model_id  # the drawn outline's
            assert [m.model_id for m in console.state.list_models()] == [model_id]
        a, b = rigs["rig-a"], rigs["rig-b"]
        r = b.post(f"{API}/models/{made['rig-a'][1]}/activate")
        assert r.status_code == 409 and "'rig-a'" in r.json()["detail"]
        second_b = b.train(made["rig-b"][0])  # activating B's second model leaves A's alone
        assert a.client.get(f"{API}/models/{made['rig-a'][1]}").json()["is_active"] is True
        assert b.client.get(f"{API}/models/{made['rig-b'][1]}").json()["is_active"] is False
        assert b.client.get(f"{API}/models/{second_b}").json()["is_active"] is True
        # A trial on B may still name A's model explicitly.
        body = {**b.trial_body(), "model_id": made["rig-a"][1]}
        r = b.post(f"{API}/jobs", json=body)
        assert r.status_code == 202 and b.wait_job(r.json()["id"])["state"] == "succeeded"


@BOTH_STORES
def test_cancelling_another_rigs_job_is_409_naming_the_rig(tmp_path, database_url):
    held = FakeToolkit(hold=threading.Event(), hold_at=2)
    with consoles(tmp_path, shared_url(tmp_path, database_url), fakes={"rig-a": held}) as rigs:
        a, b = rigs["rig-a"], rigs["rig-b"]
        held.hold.set()
        prepared(a)
        prepared(b)
        held.hold = threading.Event()
        running = a.start_held()
        r = b.post(f"{API}/jobs/{running}/cancel")
        assert r.status_code == 409 and r.json()["error"] == "ConflictError"
        assert "rig 'rig-a'" in r.json()["detail"] and "'rig-b'" in r.json()["detail"]
        assert a.client.get(f"{API}/jobs/{running}").json()["state"] == "running"
        assert a.post(f"{API}/jobs/{running}/cancel").status_code == 200
        held.hold.set()
        assert a.wait_job(running)["state"] == "cancelled"


@BOTH_STORES
def test_start_up_recovery_touches_only_this_rigs_unfinished_jobs(tmp_path, database_url):
    """Rig B's console crashed and restarts while rig A runs a trial: B's leftovers end
    interrupted, A's running job and trial are left to A."""
    url = shared_url(tmp_path, database_url)
    held = FakeToolkit(hold=threading.Event(), hold_at=2)
    with running_console(tmp_path / "rig-a", fakes=held, database_url=url, rig_id="rig-a",
                         artifact_dir=tmp_path / "shared-artifacts") as a:
        held.hold.set()
        prepared(a)
        held.hold = threading.Event()
        running_a = a.start_held()
        ghost = Database.from_url(url, rig_id="rig-b")  # what B's crashed console left
        try:
            with ghost.session() as s:
                stale = job_store.create_job(s, "trial", {}, "ghost").id
                job_store.mark_running(s, stale)
                stale_trial = trial_store.create_trial(
                    s, job_id=stale, controller="ssm", target_x_mm=60.0, target_y_mm=0.0,
                    imaging_budget=0, stage_offset_mm=0.0, steps=4, software_version="0",
                    operator="ghost", provenance={}).id
        finally:
            ghost.dispose()
        with running_console(tmp_path / "rig-b", database_url=url, rig_id="rig-b",
                             artifact_dir=tmp_path / "shared-artifacts") as b:
            assert b.client.get(f"{API}/jobs/{stale}").json()["state"] == "interrupted"
            assert b.client.get(f"{API}/trials/{stale_trial}").json()["status"] == "interrupted"
            assert b.client.get(f"{API}/jobs/{running_a}").json()["state"] == "running"
            mine = b.client.get(f"{API}/trials", params={"rig": "rig-a"}).json()["items"]
            assert [t["status"] for t in mine] == ["running"]
        held.hold.set()
        assert a.wait_job(running_a)["state"] == "succeeded"


@pytest.mark.postgres
@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_each_rig_bootstraps_from_its_own_datasets_and_models(tmp_path, database_url):
    fakes = {rig: FakeToolkit() for rig in RIGS}
    with consoles(tmp_path, database_url, fakes=fakes, bootstrap="small") as rigs:
        for rig, console in rigs.items():
            names = {d["name"] for d in console.client.get(f"{API}/datasets").json()
                     if d["rig_id"] == rig}
            assert names == {f"{rig}-default"}
            active = {m["name"] for m in console.client.get(f"{API}/models").json()
                      if m["rig_id"] == rig and m["is_active"]}
            assert active == {f"{rig}-default-{k}" for k in ("nink", "link", "mbkm", "ssm",
                                                             "pcc")}
    assert [len(f.trained) for f in fakes.values()] == [5, 5]  # each rig trained its own
    with consoles(tmp_path, database_url, fakes=fakes, bootstrap="small") as rigs:
        assert len(rigs["rig-a"].client.get(f"{API}/models").json()) == 10
    assert [len(f.trained) for f in fakes.values()] == [5, 5]  # a restart trains nothing


@BOTH_STORES
def test_a_name_two_consoles_chose_at_once_goes_to_one_of_them(tmp_path, database_url,
                                                               monkeypatch):
    """Both consoles checked the name before either stored it: the artifact folder's mkdir
    decides, the loser writes nothing, and a folder whose record fails is removed."""
    from hardware.dataset import Dataset

    with consoles(tmp_path, shared_url(tmp_path, database_url)) as rigs:
        a, b = (rigs[rig].state.registry for rig in RIGS)
        dataset = a.load_dataset(rigs["rig-a"].collect(name="lab-run"))
        monkeypatch.setattr(b, "_refuse_taken_dataset", lambda name: None)
        with pytest.raises(ConflictError, match="datasets/lab-run exists already"):
            b.add_dataset(dataset.select_trials(dataset.trial_ids()[:1]), "lab-run", "collected",
                          "op")
        kept = a.list_datasets()
        assert [(d.name, d.rig_id) for d in kept] == [("lab-run", "rig-a")]
        assert Dataset.load(a.artifact_path(kept[0])).content_hash() == kept[0].content_hash

        def failing_record(*_args, **_kwargs):
            raise ConflictError("the store refused it")

        monkeypatch.setattr(b, "_record_dataset", failing_record)
        with pytest.raises(ConflictError, match="refused"):
            b.add_dataset(dataset, "never-stored", "collected", "op")
        assert not (b.datasets_dir / "never-stored").exists()


@BOTH_STORES
def test_a_console_without_the_shared_artifact_folder_says_which_setting(tmp_path,
                                                                        database_url):
    url = shared_url(tmp_path, database_url)
    with running_console(tmp_path / "rig-a", database_url=url, rig_id="rig-a",
                         artifact_dir=tmp_path / "shared-artifacts") as a:
        dataset_id, model_id = prepared(a)
    with running_console(tmp_path / "rig-b", database_url=url, rig_id="rig-b",
                         artifact_dir=tmp_path / "not-the-shared-one") as b:
        r = b.post(f"{API}/models/train", json={"dataset_id": dataset_id, "kind": "ssm"})
        job = b.wait_job(r.json()["id"])
        assert job["state"] == "failed" and "CATHETER_ARTIFACT_DIR" in job["error"]
        assert "rig 'rig-a'" in job["error"]
        # A trial's check needs the model's workspace, so it is refused before it is queued.
        r = b.post(f"{API}/jobs", json={"target": {"x_mm": 60.0, "y_mm": 0.0},
                                        "controller": "ssm", "model_id": model_id})
        assert r.status_code == 503 and "CATHETER_ARTIFACT_DIR" in r.json()["detail"], r.text
        jobs = b.client.get(f"{API}/jobs", params={"rig": "rig-b"}).json()["items"]
        assert [j["kind"] for j in jobs] == ["train"]  # nothing queued for the trial


def test_the_rig_id_setting_and_its_default(monkeypatch):
    import re

    from hardware.errors import ConfigError
    from server.settings import RIG_ID_PATTERN, default_rig_id, load_settings

    monkeypatch.setattr("socket.gethostname", lambda: "Lab PC #3 (north)" + "x" * 80)
    rig = default_rig_id("serial")
    assert re.fullmatch(RIG_ID_PATTERN, rig) and rig.endswith("-serial") and len(rig) <= 64
    assert rig.startswith("Lab-PC-3-north-x")
    assert load_settings(hardware_backend="simulated").resolved_rig_id.endswith("-simulated")
    assert load_settings(rig_id="rig-north").resolved_rig_id == "rig-north"
    for bad in ("rig north", "../rig", "", "r" * 65):
        with pytest.raises(ConfigError, match="rig_id"):
            load_settings(rig_id=bad)
