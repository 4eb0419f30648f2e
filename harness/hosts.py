"""A hosts file: which machines a run spans, and which processes each runs (docs/hosts.md).

```toml
[harness]                 # the machine that runs `swarm run` (the clock, the recorder)
address = "10.77.0.1"     # where the other hosts reach it
port = 7447               # its Zenoh router's port

[[hosts]]
name = "air"              # `swarm worker --hosts FILE --name air` runs on that machine
address = "10.77.0.2"     # its router listens here, its processes bind here
port = 7448
vehicles = [0, 1]         # the vehicle processes it runs (vehicle indices)
agents = []               # the agent processes it runs
udp_base = 21000          # its processes' UDP ports: udp_base + 2 i (vehicle), + 1 (agent)
```

Every process a host does not name runs on the harness's machine. Each host runs a Zenoh router
(from Python, `mode = "router"`), connected to the harness's; its processes are clients of their
own host's router, so the bus spans the machines router to router. A vehicle and its agent on two
hosts talk MAVLink over UDP between the two addresses.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contracts.errors import ConfigError

ROLES = ("vehicles", "agents")


@dataclass(frozen=True)
class Host:
    name: str
    address: str
    port: int
    vehicles: tuple[int, ...] = ()
    agents: tuple[int, ...] = ()
    udp_base: int = 21000

    @property
    def endpoint(self) -> str:
        """Its Zenoh router: where its processes connect."""
        return f"tcp/{self.address}:{self.port}"


@dataclass(frozen=True)
class Hosts:
    harness: Host
    """The harness's machine (its name is ``harness``): every process no other host names."""
    others: tuple[Host, ...]
    source: str = "<hosts>"

    def host_of(self, role: str, index: int) -> Host:
        """The host that runs ``role`` (``vehicle`` or ``agent``) ``index``."""
        for h in self.others:
            if index in (h.vehicles if role == "vehicle" else h.agents):
                return h
        return self.harness

    def by_name(self, name: str) -> Host:
        for h in self.others:
            if h.name == name:
                return h
        raise ConfigError(f"{self.source}: no host named {name!r} (hosts: {', '.join(h.name for h in self.others)})")

    def check(self, members: int) -> None:
        """Every index a host names is a member of a run of ``members`` vehicles."""
        for h in self.others:
            for role in ROLES:
                bad = [i for i in getattr(h, role) if not 0 <= i < members]
                if bad:
                    raise ConfigError(f"{self.source}: host {h.name!r} names {role} {bad}, the run has {members}")


def load_hosts(path: Path) -> Hosts:
    """Read and check a hosts file; ``ConfigError`` names the file, the field and the reason."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    source = str(path)
    unknown = set(data) - {"harness", "hosts"}
    if unknown:
        raise ConfigError(f"{source}: unknown table {sorted(unknown)[0]!r} (known: harness, hosts)")
    harness = _host(data.get("harness"), "harness", source, named=False)
    listed = data.get("hosts", [])
    if not isinstance(listed, list):
        raise ConfigError(f"{source}: hosts must be an array of tables ([[hosts]])")
    others = tuple(_host(h, f"hosts[{i}]", source, named=True) for i, h in enumerate(listed))
    names = [h.name for h in others]
    if len(set(names)) != len(names) or "harness" in names:
        raise ConfigError(f"{source}: host names must be distinct and not 'harness', got {names}")
    for role in ROLES:
        taken = [i for h in others for i in getattr(h, role)]
        if len(set(taken)) != len(taken):
            raise ConfigError(f"{source}: a {role[:-1]} is named by two hosts: {sorted(taken)}")
    return Hosts(harness, others, source)


def _host(t: Any, where: str, source: str, named: bool) -> Host:
    if not isinstance(t, dict):
        raise ConfigError(f"{source}: {where} must be a table")
    known = {"address", "port"} | ({"name", "vehicles", "agents", "udp_base"} if named else set())
    for key in t:
        if key not in known:
            raise ConfigError(f"{source}: {where}.{key}: unknown field (known: {', '.join(sorted(known))})")
    name = t.get("name", "harness")
    address, port = t.get("address"), t.get("port", 0)
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"{source}: {where}.name: a name of letters, digits, - and _, got {name!r}")
    if not isinstance(address, str) or not address:
        raise ConfigError(f"{source}: {where}.address: required, an IP address or host name")
    if not _port(port):
        raise ConfigError(f"{source}: {where}.port: required, 1..65535, got {port!r}")
    ids = {role: t.get(role, []) for role in ROLES}
    for role, value in ids.items():
        if not isinstance(value, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in value):
            raise ConfigError(f"{source}: {where}.{role}: a list of indices, got {value!r}")
    base: Any = t.get("udp_base", 21000)
    if not _port(base) or base + 512 > 65535:
        raise ConfigError(f"{source}: {where}.udp_base: 1..65023, got {base!r}")
    return Host(name, address, int(port), tuple(ids["vehicles"]), tuple(ids["agents"]), int(base))


def _port(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= 65535
