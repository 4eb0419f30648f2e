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


def test_a_groups_bundle_reaches_every_inbox_as_its_members_messages(router: tuple[str, zenoh.Session]) -> None:
    """A group's publishers put through one ``Bundler``: a subscriber of ``vehicle/*/truth`` (an
    ``Inbox``) and one of everything (a ``PolledInbox``, the recorder's) each get every member's
    message with its own key, stamp and sequence number, in the order they were added."""
    endpoint, session = router
    keys = bus.Keys("t3")
    inbox, polled = bus.Inbox(session, keys.vehicle("*", "truth")), bus.PolledInbox(session, keys.everything)
    with bus.open_session(endpoint) as client:
        bundle = bus.Bundler(client, bus.bundle_key(keys, "vehicle", (4, 5, 6), "truth"), parts_per_sample=2)
        publishers = [bus.Publisher(client, keys.vehicle(i, "truth"), bundle) for i in (4, 5, 6)]
        for tick in range(3):
            for i, p in zip((4, 5, 6), publishers):
                p.put(tick * 100, f"{i}:{tick}".encode())
            bundle.flush()
        bundle.flush()  # nothing added: nothing put
        expected = [
            (keys.vehicle(i, "truth"), tick * 100, f"{i}:{tick}".encode(), tick) for tick in range(3) for i in (4, 5, 6)
        ]
        got = [inbox.get(5.0) for _ in range(9)]
        assert [(r.key, r.time_ns, r.payload, r.seq) for r in got] == expected
        assert [p.sent for p in publishers] == [3, 3, 3]
        taken: list[bus.Received] = []
        while len(taken) < 9:
            taken += polled.take_all()
        assert [(r.key, r.time_ns, r.payload, r.seq) for r in taken] == expected
        client.put(bus.bundle_key(keys, "vehicle", (4, 6), "truth"), b"junk", attachment=bus.BUNDLE_MARK)
        junk = inbox.get(5.0)
        assert (junk.key, junk.time_ns, junk.seq, junk.payload) == ("swarm/t3/vehicle/4-6/truth", -1, -1, b"junk")
        with pytest.raises(bus.BusTimeout):
            inbox.get(0.2)


def test_a_bundle_that_does_not_parse_or_names_a_stranger_comes_unstamped() -> None:
    """The edge of bundles: anything but well-formed parts of the bundle's own members is one
    unstamped message (which the harness and the recorder refuse and count), never an exception."""
    import random

    key = "swarm/r/agent/10-12/state"
    payload = b"".join(bus.pack_part(f"swarm/r/agent/{i}/state", 7, i, b"{}") for i in (10, 11, 12))
    assert [r.key for r in bus.unbundle(key, payload)] == [f"swarm/r/agent/{i}/state" for i in (10, 11, 12)]
    strangers = [
        bus.pack_part(stranger, 7, 0, b"{}")
        for stranger in ("swarm/r/agent/13/state", "swarm/r/agent/1/state", "swarm/r/vehicle/11/state")
    ] + [bus.pack_part("swarm/x/agent/11/state", 7, 0, b"{}"), bus.pack_part("swarm/r/agent/11/tick", 7, 0, b"")]
    rng = random.Random(3)
    cut = [payload[: rng.randrange(1, len(payload))] for _ in range(50)]
    noise = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))) for _ in range(200)]
    for junk in strangers + cut + noise:
        try:
            parts = bus.unbundle(key, junk)
        except ValueError:
            continue
        assert all(p.key.removeprefix("swarm/r/agent/").split("/")[0] in ("10", "11", "12") for p in parts), junk
    for not_a_bundle in ("swarm/r/agent/3/state", "swarm/r/agent/5-2/state", "swarm/r/robot/1-2/state"):
        with pytest.raises(ValueError):
            bus.unbundle(not_a_bundle, payload)
