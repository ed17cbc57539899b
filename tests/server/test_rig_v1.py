"""The protocol-1 adapter (server/rig_v1.py) is temporary: these tests say when to drop it."""

from __future__ import annotations

from hardware.session import RigSession

CONTRACT_ADDITIONS = ("zero_targets", "reconnect", "take_fault_events")


def test_the_v1_adapter_is_still_needed():
    present = [name for name in CONTRACT_ADDITIONS if hasattr(RigSession, name)]
    assert not present, (
        f"hardware.session.RigSession has {present} now: delete server/rig_v1.py, let "
        "server.app.open_console_rig return open_session(config), and delete this file")
