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

With a ``[tls]`` table the links between hosts use TLS with client certificates, and Zenoh's
access control lets only the listed certificate names publish or subscribe:

```toml
[tls]
ca = "ca.pem"                 # the CA that signed every host's certificate (paths: next to this file)
certificate = "host.pem"      # each host's own certificate and key, at these paths on that host
private_key = "host.key"
common_names = ["swarm-host"] # the certificates' names that may publish and subscribe
```

Each router then listens on ``tls/<address>:<port>`` for the other hosts and on
``tcp/127.0.0.1:<port + 1>`` for its own machine's processes (loopback: what a single-host run
trusts); a stranger on the network without a certificate of the CA is refused at the handshake,
one with a certificate of another name by access control (docs/security.md).

Every process a host does not name runs on the harness's machine. Each host runs a Zenoh router
(from Python, `mode = "router"`), connected to the harness's; its processes are clients of their
own host's router, so the bus spans the machines router to router. A vehicle and its agent on two
hosts talk MAVLink over UDP between the two addresses.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from contracts.errors import ConfigError

ROLES = ("vehicles", "agents")
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
"""Everything access control can allow (it allows all of it to the members, nothing to others)."""


@dataclass(frozen=True)
class Tls:
    ca: Path
    certificate: Path
    private_key: Path
    common_names: tuple[str, ...]


@dataclass(frozen=True)
class Host:
    name: str
    address: str
    port: int
    vehicles: tuple[int, ...] = ()
    agents: tuple[int, ...] = ()
    udp_base: int = 21000

    tls: bool = False

    @property
    def endpoint(self) -> str:
        """Its Zenoh router, where the other hosts reach it."""
        return f"{'tls' if self.tls else 'tcp'}/{self.address}:{self.port}"

    @property
    def local_endpoint(self) -> str:
        """Where its own machine's processes connect: the router's endpoint, or with TLS its
        loopback listener on port + 1."""
        return f"tcp/127.0.0.1:{self.port + 1}" if self.tls else self.endpoint


@dataclass(frozen=True)
class Hosts:
    harness: Host
    """The harness's machine (its name is ``harness``): every process no other host names."""
    others: tuple[Host, ...]
    source: str = "<hosts>"
    tls: Tls | None = None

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
    unknown = set(data) - {"harness", "hosts", "tls"}
    if unknown:
        raise ConfigError(f"{source}: unknown table {sorted(unknown)[0]!r} (known: harness, hosts, tls)")
    tls = _tls(data["tls"], path.parent, source) if "tls" in data else None
    harness = dataclasses.replace(_host(data.get("harness"), "harness", source, named=False), tls=tls is not None)
    listed = data.get("hosts", [])
    if not isinstance(listed, list):
        raise ConfigError(f"{source}: hosts must be an array of tables ([[hosts]])")
    others = tuple(
        dataclasses.replace(_host(h, f"hosts[{i}]", source, named=True), tls=tls is not None)
        for i, h in enumerate(listed)
    )
    names = [h.name for h in others]
    if len(set(names)) != len(names) or "harness" in names:
        raise ConfigError(f"{source}: host names must be distinct and not 'harness', got {names}")
    for role in ROLES:
        taken = [i for h in others for i in getattr(h, role)]
        if len(set(taken)) != len(taken):
            raise ConfigError(f"{source}: a {role[:-1]} is named by two hosts: {sorted(taken)}")
    return Hosts(harness, others, source, tls)


def _tls(t: Any, base: Path, source: str) -> Tls:
    if not isinstance(t, dict) or set(t) != {"ca", "certificate", "private_key", "common_names"}:
        raise ConfigError(f"{source}: tls needs exactly ca, certificate, private_key and common_names")
    files = {}
    for key in ("ca", "certificate", "private_key"):
        if not isinstance(t[key], str):
            raise ConfigError(f"{source}: tls.{key}: a file name")
        files[key] = (base / t[key]).resolve()
    names = t["common_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"{source}: tls.common_names: a list of certificate names, got {names!r}")
    return Tls(files["ca"], files["certificate"], files["private_key"], tuple(names))


def router_config(hosts: Hosts, host: Host, connect: Host | None = None) -> zenoh.Config:
    """The Zenoh router of ``host``: listening for the other hosts (and, with TLS, on loopback
    for its own processes, with access control for the members' certificates), connected to
    ``connect`` if given (a worker's to the harness's; retried until it is up)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    listen = [host.endpoint] + ([host.local_endpoint] if host.tls else [])
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps([connect.endpoint]))
    tls = hosts.tls
    if tls is None:
        return conf
    for key, value in (("root_ca_certificate", tls.ca), ("enable_mtls", True)):
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(value) if isinstance(value, Path) else value))
    for side in ("listen", "connect"):
        conf.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(str(tls.private_key)))
        conf.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(str(tls.certificate)))
    conf.insert_json5("access_control", json.dumps(_access(tls)))
    return conf


def _access(tls: Tls) -> dict:
    """Zenoh access control: everything for the members' certificates and this machine's own
    processes (loopback), nothing for anyone else."""
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "members",
                "messages": list(MESSAGES),
                "flows": ["ingress", "egress"],
                "permission": "allow",
                "key_exprs": ["**"],
            }
        ],
        "subjects": [
            {"id": "hosts", "cert_common_names": list(tls.common_names)},
            {"id": "local", "interfaces": ["lo"]},
        ],
        "policies": [{"rules": ["members"], "subjects": ["hosts", "local"]}],
    }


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
