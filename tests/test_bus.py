"""The run's Zenoh bus: stamps, presence, and the ordering the recording relies on."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import zenoh

from contracts import bus
from harness.run.ports import free_port


@pytest.fixture
def router() -> Iterator[tuple[str, zenoh.Session]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with bus.open_session(endpoint, router=True) as session:
        yield endpoint, session


def test_messages_carry_their_stamp_and_presence_follows_tokens(router: tuple[str, zenoh.Session]) -> None:
    endpoint, session = router
    keys = bus.Keys("t1")
    presence = bus.Presence(session, keys)
    inbox = bus.Inbox(session, keys.everything)
    with bus.open_session(endpoint) as client:
        token = bus.declare_alive(client, keys, "agent", 3)
        while "agent/3" not in presence.alive:
            assert presence.update(5.0), "no liveliness token seen"
        bus.Publisher(client, keys.agent(3, "state")).put(123_000, b"{}")
        got = inbox.get(5.0)
        assert (got.key, got.time_ns, got.payload) == ("swarm/t1/agent/3/state", 123_000, b"{}")
        token.undeclare()
        while "agent/3" in presence.alive:
            assert presence.update(5.0), "token removal not seen"


def test_one_sessions_messages_reach_one_subscriber_in_order_across_keys(router: tuple[str, zenoh.Session]) -> None:
    """What the recording's per-vehicle order may rely on: one session's puts on several keys
    reach one (wildcard) subscriber in the order they were put. Nothing relies on more: Zenoh
    does not order two subscribers' callbacks, nor messages of different sessions (not even
    causally through the router), which is why the harness builds each agent's input itself."""
    endpoint, session = router
    inbox = bus.Inbox(session, "o/*")
    with bus.open_session(endpoint) as a:
        data, ack = bus.Publisher(a, "o/data"), bus.Publisher(a, "o/ack")
        for k in range(300):
            data.put(k, b"d")
            ack.put(k, b"a")
        got = [(r.key, r.time_ns) for r in (inbox.get(5.0) for _ in range(600))]
        assert got == [(key, k) for k in range(300) for key in ("o/data", "o/ack")]
