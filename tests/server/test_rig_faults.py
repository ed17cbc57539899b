"""Faults through the real driver and session, end to end through the console's worker on the
simulated bench (issue 10, section 5).

The console is the real app on a real bench and a real SSM controller; the bench's port is
wrapped in a FaultyTransport and its camera in a FaultyCamera (open_session's hooks). Each
fault is injected from inside a running trial job, right after its first move was stored.
A fault the driver's retries recover lets the job succeed and is logged and counted in the
trial's record; any other ends the job with a reason naming it, the samples so far kept, at
zero targets (or vented by the watchdog where the link is gone), and the next job runs on
the same console. After every test, no target beyond the limits was ever accepted.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_fakes import LOCAL_URL, Console, health, make_settings, wait_until

from hardware.camera.faults import FaultyCamera
from hardware.protocol import LatchReason
from hardware.session import RigConfig, RigSession
from server.app import create_app
from server.jobs import Toolkit
from tests.hardware.test_faults import RECOVERED_FAULTS, Rig, open_faulty_bench

API = "/api/v1"
INJECT_AFTER = 1  # samples stored first: the initial image and the first move
STEPS = 4
ENDED = ("succeeded", "failed", "cancelled")


@dataclass
class Injector:
    """Calls `fault` from the trial's own thread once `INJECT_AFTER` + 1 samples are in."""

    fault: Callable[[], None] | None = None
    seen: int = 0

    def arm(self, fault: Callable[[], None]) -> None:
        self.fault, self.seen = fault, 0

    def wrap(self, run_trial: Callable[..., Any]) -> Callable[..., Any]:
        def run(*args: Any, on_sample: Callable[[Any], None], **kwargs: Any) -> Any:
            def sample(s: Any) -> None:
                on_sample(s)
                self.seen += 1
                if self.seen == INJECT_AFTER + 1 and self.fault is not None:
                    fault, self.fault = self.fault, None
                    fault()

            return run_trial(*args, on_sample=sample, **kwargs)

        return run


@dataclass
class FaultRig(Rig):
    """The faulty bench (tests/hardware/test_faults.py) under a running console."""

    console: Console
    injector: Injector
    target: dict[str, float]

    def trial_body(self) -> dict:
        return {"target": self.target, "controller": "ssm"}

    def run(self, fault: Callable[[], None] | None = None) -> tuple[dict, dict]:
        """A trial with `fault` injected mid-way: (its job, its trial with samples)."""
        if fault is not None:
            self.injector.arm(fault)
        r = self.console.post(f"{API}/jobs", json=self.trial_body())
        assert r.status_code == 202, r.text
        job = self.console.wait_job(r.json()["id"], ENDED)
        newest = self.console.client.get(f"{API}/trials", params={"limit": 1}).json()
        (item,) = newest["items"]
        assert item["job_id"] == job["id"]
        return job, self.console.client.get(f"{API}/trials/{item['id']}").json()


@pytest.fixture(scope="module")
def module_rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultRig]:
    rigs: list[Rig] = []
    injector = Injector()

    def open_rig(config: RigConfig) -> RigSession:
        rigs.append(open_faulty_bench(config))
        return rigs[-1].session

    real = Toolkit()
    toolkit = replace(real, run_trial=injector.wrap(real.run_trial))
    settings = make_settings(tmp_path_factory.mktemp("faults"), rig_seed=2, trial_steps=STEPS)
    app = create_app(settings, open_rig=open_rig, toolkit=toolkit)
    with TestClient(app, base_url=LOCAL_URL) as client:
        (bench,) = rigs
        console = Console(client, bench.session, None, {})  # type: ignore[arg-type]
        dataset_id = console.collect(sizes=(60, 60))
        console.train(dataset_id)
        # a pose the bench really reached: the sample nearest the middle of the data
        xy = console.state.registry.load_dataset(dataset_id).states[:, :2]
        x_mm, y_mm = xy[np.argmin(np.linalg.norm(xy - xy.mean(axis=0), axis=1))]
        yield FaultRig(bench.session, bench.firmware, bench.transport, bench.camera, console,
                       injector, {"x_mm": float(x_mm), "y_mm": float(y_mm)})


@pytest.fixture
def rig(module_rig: FaultRig) -> Iterator[FaultRig]:
    """The module's console, put back in order: faults cleared, connected, not latched;
    afterwards, the firmware never accepted a target beyond the limits."""
    r = module_rig
    r.clear_faults()
    wait_until(lambda: health(r.console)["connected"], "the worker reconnected")
    if health(r.console)["estop_latched"]:
        assert r.console.post(f"{API}/estop/reset").status_code == 200
    yield r
    low, high = r.firmware.target_extremes_kpa
    limits = r.session.limits
    assert limits.min_pressure_kpa <= low and high <= limits.max_pressure_kpa


def fault_kinds(trial: dict) -> list[str]:
    return [f["kind"] for f in trial["provenance"]["faults"]]


def phases(trial: dict) -> list[str]:
    return [s["phase"] for s in trial["samples"]]


def assert_at_zero(r: FaultRig) -> None:
    assert r.firmware.targets_kpa == (0.0, 0.0) and not r.firmware.estop_latched
    assert health(r.console)["commanded_kpa"] == [0.0, 0.0]


# --------------------------------------------------------------------------- recovered
@pytest.mark.parametrize(("inject", "kind"), RECOVERED_FAULTS)
def test_a_recovered_fault_lets_the_job_go_on_and_is_logged_and_counted(
        rig: FaultRig, inject: Callable[[FaultRig], None], kind: str,
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="server.jobs.worker")
    job, trial = rig.run(lambda: inject(rig))
    assert job["state"] == "succeeded", job["error"]
    assert kind in fault_kinds(trial)
    assert trial["fault_count"] == len(fault_kinds(trial)) == job["result"]["fault_count"]
    assert trial["status"] == "succeeded" and phases(trial).count("move") == STEPS
    assert f"recovered rig fault (job {job['id']}): {kind}" in caplog.text
    assert_at_zero(rig)


# --------------------------------------------------------------------------- link faults
def test_replies_lost_beyond_the_retries_end_the_job_as_a_timeout_at_zero(rig: FaultRig) -> None:
    job, trial = rig.run(lambda: rig.transport.drop_replies(3))
    assert job["state"] == "failed"
    assert "rig fault" in job["error"] and "PSET failed after 3 attempts" in job["error"]
    assert trial["status"] == "failed" and "DeviceTimeoutError" in trial["error"]
    assert phases(trial) == ["initial", "move"]  # kept
    assert_at_zero(rig)
    assert health(rig.console)["connected"] is True


def test_an_unplugged_port_ends_the_job_the_watchdog_vents_and_the_console_recovers(
        rig: FaultRig) -> None:
    job, trial = rig.run(lambda: rig.transport.unplug())
    ended = time.monotonic()
    assert job["state"] == "failed" and "DeviceConnectionError" in job["error"]
    assert "unplugged" in job["error"] and "zeroing the chambers failed" in job["error"]
    assert trial["status"] == "failed" and phases(trial) == ["initial", "move"]
    wait_until(lambda: health(rig.console)["connected"] is False, "connected: false")
    # energised and silent: the firmware's watchdog vents and latches on its own
    wait_until(lambda: rig.firmware.latch_reason is LatchReason.WATCHDOG, "the watchdog",
               timeout_s=rig.firmware.watchdog_ms / 1000 + 3.0)
    assert time.monotonic() - ended < rig.firmware.watchdog_ms / 1000 + 3.0
    assert rig.firmware.vented and rig.firmware.targets_kpa == (0.0, 0.0)
    assert health(rig.console)["connected"] is False  # still unplugged
    rig.transport.replug()
    wait_until(lambda: health(rig.console)["connected"] is True, "connected: true again")
    state = health(rig.console)
    assert state["estop_latched"] and state["latch_reason"] == "watchdog" and state["vented"]
    refused = rig.console.post(f"{API}/jobs", json=rig.trial_body())
    assert refused.status_code == 409 and refused.json()["error"] == "EStopLatchedError"
    assert rig.console.post(f"{API}/estop/reset").json()["latched"] is False  # the operator
    again, _ = rig.run()
    assert again["state"] == "succeeded", again  # no restart needed
    assert_at_zero(rig)


# --------------------------------------------------------------------------- firmware faults
def test_a_pump_fault_ends_the_job_with_the_firmwares_message_at_zero(rig: FaultRig) -> None:
    job, trial = rig.run(rig.firmware.inject_pump_fault)
    assert job["state"] == "failed" and "INTERNAL" in job["error"]
    assert "pump fault: chamber 1 pump stalled" in job["error"]
    assert phases(trial) == ["initial", "move"] and trial["status"] == "failed"
    assert_at_zero(rig)


def test_a_sensor_failure_vents_latches_and_ends_the_job_naming_it(rig: FaultRig) -> None:
    job, trial = rig.run(lambda: rig.firmware.fail_sensor(2))
    assert job["state"] == "failed" and "chamber 2 not answering" in job["error"]
    assert "SensorFaultError" in job["error"]
    assert trial["status"] == "failed" and phases(trial)[:2] == ["initial", "move"]
    wait_until(lambda: health(rig.console)["estop_latched"], "the firmware's latch in health")
    state = health(rig.console)
    assert state["latch_reason"] == "sensor" and state["sensor_faults"] == 0b10
    assert state["vented"] and state["commanded_kpa"] == [0.0, 0.0]
    refused = rig.console.post(f"{API}/estop/reset")  # the sensor still fails
    assert refused.status_code == 503 and "chamber 2" in refused.json()["detail"]
    rig.firmware.restore_sensor(2)
    assert rig.console.post(f"{API}/estop/reset").json()["latched"] is False
    again, _ = rig.run()
    assert again["state"] == "succeeded", again
    assert health(rig.console)["sensor_faults"] == 0


# --------------------------------------------------------------------------- camera faults
@pytest.mark.parametrize(
    ("inject", "named"),
    [
        (lambda c: c.lose_marker(1), "MarkerNotVisibleError: marker 'tip'"),
        (lambda c: c.time_out(2), "camera: no frame in 2 reads"),
        (lambda c: c.unplug(), "camera device gone"),
    ],
    ids=["marker-lost", "frame-timeouts", "camera-gone"],
)
def test_a_camera_fault_ends_the_job_naming_it_at_zero(
        rig: FaultRig, inject: Callable[[FaultyCamera], None], named: str) -> None:
    job, trial = rig.run(lambda: inject(rig.camera))
    assert job["state"] == "failed" and "rig fault" in job["error"] and named in job["error"]
    # the next image after the fault is the settling one: every move is kept
    assert phases(trial) == ["initial"] + ["move"] * STEPS and trial["status"] == "failed"
    assert_at_zero(rig)
    gone = named == "camera device gone"
    wait_until(lambda: health(rig.console)["camera_available"] is not gone, "camera state")
    assert health(rig.console)["connected"] is True  # the serial link never went
    rig.camera.replug()
    again, _ = rig.run()
    assert again["state"] == "succeeded", again
    wait_until(lambda: health(rig.console)["camera_available"], "the camera back in health")
