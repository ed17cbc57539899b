"""The worker's safety promises on the fake rig: the e-stop waits for nothing, every job
ends at zero targets, the latch and its reason are shown and never clear by themselves, and
faults are recorded, end jobs with their name, and are recovered from without a restart."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import pytest
from server_fakes import WAIT_S, FakeToolkit, health, running_console, wait_until

from hardware.errors import DeviceError
from server.scene.panel import status_markdown

API = "/api/v1"


def test_each_job_kind_runs_from_a_module_of_its_own(console_app):
    runners = console_app.state.worker._runners
    assert {kind: f.__module__ for kind, f in runners.items()} == {
        kind: f"server.jobs.{kind}" for kind in ("trial", "collect", "train", "experiment")}


# --------------------------------------------------------------------------- the e-stop
def test_the_estop_and_health_answer_while_every_pool_thread_and_the_store_are_stuck(held):
    """Slow requests hold every thread of the API's pool (AnyIO's 40 before the cap,
    ``api_threads`` now) with more waiting, and the store blocks every write: the e-stop
    still latches, vents and answers, and health still answers."""
    running = held.start_held()
    queued = held.submit()
    release = threading.Event()
    registry = held.state.registry
    blocked_reads = threading.Semaphore(0)

    def stuck_list_datasets():
        blocked_reads.release()
        release.wait(WAIT_S * 2)
        return []

    registry.list_datasets = stuck_list_datasets
    pool = held.state.settings.api_threads
    readers = [threading.Thread(target=held.client.get, args=(f"{API}/datasets",), daemon=True)
               for _ in range(pool + 10)]
    for reader in readers:
        reader.start()
    for _ in range(pool):
        assert blocked_reads.acquire(timeout=WAIT_S), "the pool never filled up"
    from server.db import jobs as job_store

    real_mark_finished = job_store.mark_finished
    job_store.mark_finished = lambda *a, **k: (release.wait(WAIT_S * 2),
                                               real_mark_finished(*a, **k))[1]
    answers: dict[str, dict] = {}
    try:
        def press() -> None:
            answers["estop"] = held.client.post(f"{API}/estop").json()
            answers["health"] = health(held)

        presser = threading.Thread(target=press, daemon=True)
        presser.start()
        presser.join(WAIT_S)
        assert not presser.is_alive(), "the e-stop waited behind the pool or the store"
    finally:
        job_store.mark_finished = real_mark_finished
        release.set()
        held.fakes.hold.set()
    assert answers["estop"]["latched"] is True and answers["estop"]["latch_reason"] == "estop"
    assert set(answers["estop"]["cancelled_job_ids"]) == {running, queued}
    assert held.session.vents == 1
    assert answers["health"]["estop_latched"] is True
    assert held.wait_job(running)["state"] == "cancelled"
    assert held.wait_job(queued)["state"] == "cancelled"


def test_the_rest_estop_writes_the_vent_on_the_event_loop_thread_itself(console_app):
    """No thread handoff before the line leaves (under load, one costs a round of the GIL):
    the VENT is written by the thread that runs the request, the event loop's."""
    loop_thread = console_app.client.portal.call(lambda: threading.current_thread().name)
    assert console_app.client.post(f"{API}/estop").json()["latched"] is True
    assert console_app.session.vent_threads == [loop_thread]


def test_the_api_thread_pool_is_capped_to_api_threads(tmp_path):
    import anyio.to_thread

    with running_console(tmp_path, api_threads=3) as console:
        limiter = console.client.portal.call(anyio.to_thread.current_default_thread_limiter)
        assert limiter.total_tokens == 3


def test_the_gil_switch_interval_is_short_while_serving_and_restored_after(tmp_path):
    import sys

    before = sys.getswitchinterval()
    with running_console(tmp_path, gil_switch_interval_s=0.002) as console:
        assert console.client.portal.call(sys.getswitchinterval) == 0.002
    assert sys.getswitchinterval() == before


def test_a_vent_that_fails_is_a_503_and_the_console_stays_latched(console_app):
    def broken_vent():
        raise DeviceError("fake: no reply to VENT after 3 tries")

    console_app.state.worker._venter._send_vent = lambda: broken_vent
    r = console_app.client.post(f"{API}/estop")
    assert r.status_code == 503 and "vent failed" in r.json()["detail"]
    assert "no reply to VENT" in r.json()["detail"]
    assert health(console_app)["estop_latched"] is True


# --------------------------------------------------------------------------- zero targets
def test_every_way_out_of_a_job_ends_at_zero_targets_and_only_the_estop_vents(tmp_path):
    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes) as console:
        console.train(console.collect())
        session = console.session

        def ends_at_zero(job: dict, state: str) -> None:
            assert job["state"] == state, job
            assert session.commands[-1] == ("zero", [0.0, 0.0]), session.commands[-3:]
            assert health(console)["commanded_kpa"] == [0.0, 0.0]

        ends_at_zero(console.wait_job(console.submit()), "succeeded")
        body = {**console.trial_body()}
        body["target"] = {**body["target"], "theta_deg": 85.0}  # the fake runner refuses
        r = console.post(f"{API}/jobs", json=body)
        ends_at_zero(console.wait_job(r.json()["id"]), "failed")

        def crashing(rig, *args, **kwargs):
            rig.set_pressures_kpa([20.0, 5.0])
            raise ZeroDivisionError("a bug in a controller")

        worker = console.state.worker
        toolkit = worker.toolkit
        worker.toolkit = replace(toolkit, run_trial=crashing)
        job = console.wait_job(console.submit())
        assert job["message"] == "internal error: a bug in a controller"
        ends_at_zero(job, "failed")
        worker.toolkit = toolkit

        fakes.hold, fakes.hold_at = threading.Event(), 2
        running = console.start_held()
        assert health(console)["commanded_kpa"] != [0.0, 0.0]
        console.post(f"{API}/jobs/{running}/cancel")
        ends_at_zero(console.wait_job(running), "cancelled")
        assert session.vents == 0  # normal ends never vent

        running = console.start_held()
        console.client.post(f"{API}/estop")
        fakes.hold.set()
        assert console.wait_job(running)["state"] == "cancelled"
        assert session.vents == 1 and session.commands[-1][0] != "zero"  # vented, not zeroed
        state = health(console)
        assert state["vented"] is True and state["commanded_kpa"] == [0.0, 0.0]


def test_health_reports_commanded_targets_vent_and_latch_beside_the_pressures(held):
    state = health(held)
    assert state["commanded_kpa"] == [0.0, 0.0] and state["vented"] is False
    assert state["latch_reason"] == "none" and state["sensor_faults"] == 0
    held.start_held()
    wait_until(lambda: health(held)["commanded_kpa"] != [0.0, 0.0], "commanded in health")
    assert health(held)["commanded_kpa"] == health(held)["pressures_kpa"]


def test_reset_with_nothing_latched_says_so_even_while_a_job_runs(held):
    # the job stays "still stopping" until released: otherwise it could see its cancel and
    # end before the reset below arrived (it did in one full run of three today)
    held.fakes.release_on_cancel = False
    running = held.start_held()
    r = held.post(f"{API}/estop/reset")
    assert r.status_code == 409
    assert r.json()["detail"] == "nothing to reset: the e-stop is not latched"
    held.client.post(f"{API}/estop")
    r = held.post(f"{API}/estop/reset")  # the job has not seen its cancel yet
    assert r.status_code == 409 and f"job {running} is still stopping" in r.json()["detail"]
    held.fakes.hold.set()
    held.wait_job(running)
    assert held.post(f"{API}/estop/reset").json()["latched"] is False


def test_a_watchdog_latch_shows_its_reason_and_never_clears_by_itself(held):
    held.session.firmware_latch("watchdog")
    wait_until(lambda: health(held)["estop_latched"], "the firmware's latch in health")
    assert health(held)["latch_reason"] == "watchdog" and health(held)["vented"] is True
    refused = held.post(f"{API}/jobs", json=held.trial_body())
    assert refused.status_code == 409 and refused.json()["error"] == "EStopLatchedError"
    assert "firmware watchdog" in status_markdown(held.state.latest_state(), None)
    held.session.latched, held.session.latch_reason = False, "none"  # the latch went away
    time.sleep(0.3)  # several idle refreshes
    assert health(held)["estop_latched"] is True  # the console still waits for an operator
    assert held.post(f"{API}/estop/reset").json()["latched"] is False
    assert health(held)["latch_reason"] == "none"


# --------------------------------------------------------------------------- faults
def test_a_recovered_fault_lets_the_trial_go_on_and_is_counted_in_its_record(held):
    running = held.start_held()
    held.session.recover_fault("timeout", "fake: PSET answered after a retry")
    held.session.recover_fault("garbled", "fake: CRC mismatch, repeated")
    held.fakes.hold.set()
    job = held.wait_job(running)
    assert job["state"] == "succeeded" and job["result"]["fault_count"] == 2
    trial = held.client.get(f"{API}/trials/{job['result']['trial_id']}").json()
    assert trial["fault_count"] == 2
    assert [f["kind"] for f in trial["provenance"]["faults"]] == ["timeout", "garbled"]


def test_an_unplugged_port_fails_the_job_by_name_keeps_the_samples_and_recovers(held):
    running = held.start_held()
    held.session.unplug()
    held.fakes.hold.set()
    job = held.wait_job(running)
    assert job["state"] == "failed"
    assert "rig fault" in job["error"] and "DeviceConnectionError" in job["error"]
    assert "zeroing the chambers failed" in job["error"]  # the link is gone: the watchdog
    trial = held.client.get(f"{API}/trials").json()["items"][0]
    detail = held.client.get(f"{API}/trials/{trial['id']}").json()
    assert detail["status"] == "failed" and "DeviceConnectionError" in detail["error"]
    assert len(detail["samples"]) == 2  # initial image and step 1
    wait_until(lambda: health(held)["connected"] is False, "connected: false")
    held.session.replug()
    wait_until(lambda: health(held)["connected"] is True, "connected: true again")
    assert held.session.reconnects == 1
    held.fakes.hold.set()
    assert held.wait_job(held.submit())["state"] == "succeeded"


def test_a_pump_fault_ends_the_job_with_its_name_at_zero_pressure(held):
    running = held.start_held()
    held.session.fail_next(DeviceError("ERR 9 INTERNAL: pump 1 does not build pressure"))
    held.fakes.hold.set()
    job = held.wait_job(running)
    assert job["state"] == "failed" and "pump 1" in job["error"]
    assert held.session.commands[-1] == ("zero", [0.0, 0.0])
    assert health(held)["pressures_kpa"] == [0.0, 0.0]


def test_a_sensor_fault_latch_fails_the_job_naming_it(held):
    running = held.start_held()
    held.session.firmware_latch("sensor", sensor_faults=0b01)
    held.fakes.hold.set()
    job = held.wait_job(running)
    assert job["state"] == "failed" and "firmware latched by itself (sensor)" in job["error"]
    state = health(held)
    assert state["latch_reason"] == "sensor" and state["sensor_faults"] == 1
    assert state["estop_latched"] is True


@pytest.mark.parametrize("fault", ["timeout", "reconnect", "camera"])
def test_faults_while_idle_belong_to_no_trial(held, fault):
    held.session.recover_fault(fault, "fake: while idle")
    wait_until(lambda: not held.session.fault_events, "the idle worker took the fault")
    held.fakes.hold.set()
    job = held.wait_job(held.submit())
    assert job["result"]["fault_count"] == 0


# --------------------------------------------------------------------------- the event loop
def test_the_csv_import_parses_in_a_child_process_while_health_answers(ready, monkeypatch):
    """A parse in this process (on the loop, or in a thread holding the GIL) would stall
    the e-stop and the health check; a stuck in-process parse must not be reached."""
    from hardware.dataset import CSV_NAME, Dataset

    console, dataset_id, _ = ready
    registry = console.state.registry
    data = (registry.artifact_path(registry.get_dataset(dataset_id)) / CSV_NAME).read_bytes()
    entered, release = threading.Event(), threading.Event()
    original = Dataset.read_csv.__func__

    def stuck_parse(cls, *args, **kwargs):
        entered.set()
        release.wait(WAIT_S)
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(Dataset, "read_csv", classmethod(stuck_parse))
    answers: dict[str, int] = {}

    def post() -> None:
        answers["import"] = console.post(f"{API}/datasets/import", params={"name": "big"},
                                         content=data).status_code

    importer = threading.Thread(target=post, daemon=True)
    importer.start()
    try:
        checker = threading.Thread(
            target=lambda: answers.__setitem__("health", health(console)["connected"]),
            daemon=True)
        checker.start()
        checker.join(WAIT_S)
        assert answers.get("health") is True, "health waited behind the import"
        importer.join(WAIT_S)
    finally:
        release.set()
    assert not entered.is_set(), "the CSV was parsed in the console's process"
    assert answers["import"] == 201
    listed = {d["name"]: d for d in console.client.get(f"{API}/datasets").json()}
    assert listed["big"]["n_samples"] == 60 and listed["big"]["source"] == "imported"


def test_an_oversized_import_is_refused_and_leaves_nothing_behind(ready, monkeypatch):
    from server.api.routes import datasets

    console, _, _ = ready
    monkeypatch.setattr(datasets, "MAX_CSV_BYTES", 1000)
    body = b"trial,p1_cmd_kpa,p2_cmd_kpa,x_mm,y_mm,theta_deg\n" + b"0,1,2,3,4,5\n" * 200
    r = console.post(f"{API}/datasets/import", params={"name": "huge"}, content=body)
    assert r.status_code == 422 and "larger than 1000 bytes" in r.json()["detail"]
    leftovers = [p.name for p in console.state.registry.datasets_dir.iterdir()]
    assert "huge" not in leftovers and not any(n.startswith(".import") for n in leftovers)


def test_ordinary_requests_wait_their_turn_but_never_the_estop_or_health(tmp_path):
    """With one slot taken by a stuck request, the next ordinary one waits; the e-stop and
    the health check go straight through (the admission keeps the loop's turns short)."""
    with running_console(tmp_path, api_concurrency=1) as console:
        release, entered = threading.Event(), threading.Event()

        def stuck_list_datasets():
            entered.set()
            release.wait(WAIT_S)
            return []

        console.state.registry.list_datasets = stuck_list_datasets
        first = threading.Thread(target=console.client.get, args=(f"{API}/datasets",),
                                 daemon=True)
        first.start()
        assert entered.wait(WAIT_S)
        answered: list[int] = []
        second = threading.Thread(
            target=lambda: answered.append(console.client.get(f"{API}/jobs").status_code),
            daemon=True)
        second.start()
        time.sleep(0.3)  # answered in milliseconds, were it let in
        try:
            assert health(console)["connected"] is True
            assert console.client.post(f"{API}/estop").json()["latched"] is True
            assert answered == []  # still waiting for the slot
        finally:
            release.set()
        second.join(WAIT_S)
        assert answered == [200]
