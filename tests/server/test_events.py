"""The event bus: every subscriber gets each event in order; a full one loses its oldest."""

from __future__ import annotations

from server.events import EventBus


def test_a_full_subscription_drops_its_oldest_events_and_counts_them() -> None:
    bus = EventBus()
    with bus.subscribe(maxsize=3) as small, bus.subscribe() as large:
        for i in range(5):
            bus.publish("sample", seq=i)
        assert [e.data["seq"] for e in small.drain()] == [2, 3, 4]
        assert small.dropped == 2
        assert [e.data["seq"] for e in large.drain()] == [0, 1, 2, 3, 4]
        assert large.dropped == 0
        assert small.drain() == []


def test_an_event_is_serialised_once_for_every_stream() -> None:
    bus = EventBus()
    with bus.subscribe() as a, bus.subscribe() as b:
        bus.publish("job", job_id=7, state="running")
        (first,), (second,) = a.drain(), b.drain()
    assert first is second
    assert '"job_id": 7' in first.json_text and first.json_text is second.json_text
