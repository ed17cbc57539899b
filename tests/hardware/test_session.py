"""The rig session on the simulated bench: ownership, safety, e-stop, sensing, provenance."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from pydantic import ValidationError

from hardware.errors import EStopLatchedError, RigBusyError, SafetyLimitError
from hardware.session import RigConfig, RigSession, open_session


@pytest.fixture(scope="module")
def session() -> RigSession:
    """One bench for the module, claimed by the test thread (so it runs the ticked clock)."""
    with open_session(RigConfig(seed=3)) as s, s.claim("tests"):
        yield s


def _true_tip(session: RigSession) -> np.ndarray:
    backbone = session.backbone_mm()
    assert backbone is not None
    return backbone[-1]


def test_measured_pose_tracks_the_true_tip(session: RigSession) -> None:
    session.set_pressures_kpa([30.0, 15.0])
    session.wait_s(4.0)
    pose = session.measure_pose()
    assert np.linalg.norm(pose.as_array(2) - _true_tip(session)) < 0.5
    assert session.last_pose == pose
    session.set_pressures_kpa([0.0, 0.0])
    session.wait_s(4.0)


def test_pressures_follow_the_targets_on_the_virtual_clock(session: RigSession) -> None:
    t0 = session.now_s()
    session.set_pressures_kpa([40.0, 20.0])
    session.wait_s(3.0)
    assert session.now_s() == pytest.approx(t0 + 3.0, abs=0.02)
    np.testing.assert_allclose(session.read_pressures_kpa(), [40.0, 20.0], atol=1.5)
    session.set_pressures_kpa([0.0, 0.0])
    session.wait_s(3.0)


def test_over_limit_pressures_are_refused(session: RigSession) -> None:
    with pytest.raises(SafetyLimitError, match="kPa"):
        session.set_pressures_kpa([61.0, 0.0])
    with pytest.raises(SafetyLimitError):
        session.set_pressures_kpa([float("nan"), 0.0])


def test_only_the_owner_commands() -> None:
    errors: list[Exception] = []
    held, release = threading.Event(), threading.Event()
    with open_session(RigConfig(seed=3)) as session:
        def owner() -> None:
            with session.claim("job 1"):
                held.set()
                release.wait(5.0)

        thread = threading.Thread(target=owner)
        thread.start()
        held.wait(5.0)
        try:
            session.set_pressures_kpa([1.0, 1.0])
        except RigBusyError as e:
            errors.append(e)
        finally:
            release.set()
            thread.join()
        assert errors and "job 1" in str(errors[0])
        session.set_pressures_kpa([0.0, 0.0])  # free again


def test_vent_latches_until_reset(session: RigSession) -> None:
    session.set_pressures_kpa([30.0, 30.0])
    session.wait_s(2.0)
    session.vent()
    assert session.status().estop_latched
    session.wait_s(2.0)
    assert np.all(session.read_pressures_kpa() < 2.0)
    with pytest.raises(EStopLatchedError):
        session.set_pressures_kpa([10.0, 10.0])
    session.reset_estop()
    assert not session.status().estop_latched
    session.set_pressures_kpa([0.0, 0.0])


def test_stage_moves_the_catheter_base(session: RigSession) -> None:
    session.home_stage()
    session.wait_s(10.0)
    before = _true_tip(session).copy()
    session.move_stage_mm(10.0)
    session.wait_s(3.0)
    assert not session.stage_moving()
    assert session.stage_mm() == pytest.approx(10.0, abs=0.01)
    moved = _true_tip(session) - before
    assert moved[0] == pytest.approx(10.0, abs=0.5)
    with pytest.raises(SafetyLimitError):
        session.move_stage_mm(500.0)
    session.move_stage_mm(0.0)
    session.wait_s(3.0)


def test_provenance_names_the_bench(session: RigSession) -> None:
    prov = session.provenance()
    assert prov["backend"] == "simulated"
    assert prov["seed"] == 3
    assert len(prov["plant_config_hash"]) >= 16
    assert prov["firmware_version"]


def test_the_serial_backend_needs_its_port_and_a_whole_camera_or_none() -> None:
    with pytest.raises(ValidationError, match="serial_port"):
        RigConfig(backend="serial")
    with pytest.raises(ValidationError, match="camera_source and calibration_path"):
        RigConfig(backend="serial", serial_port="/dev/null", camera_source=0)
    RigConfig(backend="serial", serial_port="/dev/ttyACM0")  # a rig without camera
