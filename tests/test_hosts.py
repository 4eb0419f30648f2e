"""Runs that span machines: the hosts file, the plan it makes, the worker's refusals, and whole
lockstep runs with the vehicles on another host (a second router on loopback; two network
namespaces joined by a veth pair), each equal to the golden single-host run."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from agents.scenario import load_scenario
from contracts.errors import ConfigError
from harness.recording.diff import DEFAULT_IGNORE, EXACT, diff
from harness.recording.reader import Recording
from harness.run.hosts import load_hosts
from harness.run.launch import make_plan
from harness.run.ports import free_port
from harness.run.supervise import stop_process
from harness.run.worker import checked_spec

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"
PACE2 = RECORDINGS / "pace2.toml"


def _hosts_file(tmp: Path, harness: str, harness_port: int, air: str, air_port: int, udp_base: int) -> Path:
    path = tmp / "hosts.toml"
    path.write_text(
        f'[harness]\naddress = "{harness}"\nport = {harness_port}\n\n'
        f'[[hosts]]\nname = "air"\naddress = "{air}"\nport = {air_port}\nvehicles = [0, 1]\nagents = []\n'
        f"udp_base = {udp_base}\n"
    )
    return path


def test_a_hosts_file_places_each_process_and_its_addresses(tmp_path: Path) -> None:
    hosts = load_hosts(_hosts_file(tmp_path, "10.1.0.1", 7447, "10.1.0.2", 7448, 21000))
    plan = make_plan(load_scenario(PACE2), PACE2, tmp_path / "r.mcap", "pace2", hosts=hosts)
    assert plan.endpoint == "tcp/10.1.0.1:7447"
    assert plan.host("vehicle", (1,)) is hosts.others[0] and plan.host("agent", (1,)) is None
    assert plan.links[1].vehicle == ("10.1.0.2", 21002) and plan.links[1].agent[0] == "10.1.0.1"
    vehicle = plan.vehicles((1,)).argv
    assert "--bus=tcp/10.1.0.2:7448" in vehicle and "--bind=10.1.0.2:21002" in vehicle
    assert f"--bus={plan.endpoint}" in plan.agents((1,)).argv


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('[harness]\naddress = "a"\nport = 1\n[other]\n', "unknown table 'other'"),
        ('[harness]\naddress = "a"\n', "harness.port: required"),
        ('[harness]\naddress = "a"\nport = 1\n[[hosts]]\nname = "x"\naddress = "b"\nport = 2\ncolour = 1\n', "colour"),
        (
            '[harness]\naddress = "a"\nport = 1\n[[hosts]]\nname = "x"\naddress = "b"\nport = 2\nvehicles = [0]\n'
            '[[hosts]]\nname = "y"\naddress = "c"\nport = 3\nvehicles = [0]\n',
            "a vehicle is named by two hosts",
        ),
        (
            '[harness]\naddress = "a"\nport = 1\n[[hosts]]\nname = "x"\naddress = "b"\nport = 2\n' * 1
            + '[[hosts]]\nname = "x"\naddress = "c"\nport = 3\n',
            "distinct",
        ),
    ],
)
def test_a_bad_hosts_file_is_refused_naming_the_file_and_field(tmp_path: Path, text: str, reason: str) -> None:
    path = tmp_path / "h.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=reason) as err:
        load_hosts(path)
    assert str(path) in str(err.value)


def test_a_plan_across_hosts_refuses_what_is_not_played_there(tmp_path: Path) -> None:
    hosts = load_hosts(_hosts_file(tmp_path, "10.1.0.1", 7447, "10.1.0.2", 7448, 21000))
    with pytest.raises(ConfigError, match="no --group"):
        make_plan(load_scenario(PACE2), PACE2, tmp_path / "r.mcap", "p", hosts=hosts, group_size=2)
    three = RECORDINGS / "crossing3.toml"
    with pytest.raises(ConfigError, match="names vehicles \\[0, 1\\], the run has 3|the run has"):
        wide = tmp_path / "wide.toml"
        wide.write_text(_hosts_file(tmp_path, "a", 1, "b", 2, 21000).read_text().replace("[0, 1]", "[0, 1, 5]"))
        make_plan(load_scenario(three), three, tmp_path / "r.mcap", "p", hosts=load_hosts(wide))


def test_a_worker_starts_vehicles_and_agents_only_with_its_own_python(tmp_path: Path) -> None:
    spec = checked_spec({"name": "vehicle/0", "argv": ["/elsewhere/python", "-m", "vehicles", "--id=0"]}, tmp_path)
    assert spec.argv == (sys.executable, "-m", "vehicles", "--id=0")
    for bad in (
        {"name": "x", "argv": ["sh", "-c", "rm -rf /"]},
        {"name": "x", "argv": ["python", "-m", "harness.cli", "run"]},
        {"name": "x", "argv": "python -m vehicles"},
        {"argv": ["python", "-m", "vehicles"]},
    ):
        with pytest.raises(ConfigError):
            checked_spec(bad, tmp_path)


@contextlib.contextmanager
def _worker(hosts: Path, logs: Path, prefix: tuple[str, ...] = ()) -> Iterator[subprocess.Popen]:
    argv = [*prefix, sys.executable, "-m", "harness.cli", "worker", "--hosts", str(hosts), "--name", "air"]
    proc = subprocess.Popen([*argv, "--logs", str(logs)], stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        yield proc
    finally:
        stop_process(proc)


def _run(hosts: Path, out: Path, prefix: tuple[str, ...] = ()) -> None:
    argv = [*prefix, sys.executable, "-m", "harness.cli", "run", str(PACE2), "--hosts", str(hosts), "--out", str(out)]
    proc = subprocess.Popen([*argv, "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=240)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0, err[-2000:]
    result = diff(RECORDINGS / "pace2.mcap", out, EXACT, DEFAULT_IGNORE)
    assert result.equal, result.report()


@pytest.mark.slow
def test_vehicles_on_another_hosts_router_fly_the_same_run(tmp_path: Path) -> None:
    """Two routers on loopback: the vehicles on the worker's, the agents and recorder on the harness's."""
    hosts = _hosts_file(tmp_path, "127.0.0.1", free_port(), "127.0.0.1", free_port(), 30000 + os.getpid() % 20000)
    with _worker(hosts, tmp_path / "worker-logs"):
        _run(hosts, tmp_path / "spread.mcap")
    assert sorted(p.name for p in (tmp_path / "worker-logs" / "pace2").iterdir()) == ["vehicle_0.log", "vehicle_1.log"]


def _can_make_namespaces() -> str:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return "needs root and iproute2 (ip netns)"
    name = f"swprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", name], capture_output=True)
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return "" if made.returncode == 0 else f"ip netns add failed: {made.stderr.decode().strip()}"


@contextlib.contextmanager
def _namespaces() -> Iterator[tuple[str, str, str, str]]:
    """Two network namespaces joined by a veth pair, 10.77.X.1 and 10.77.X.2 on it only; deleted after."""
    tag, x = os.getpid() % 100000, os.getpid() % 250 + 1
    a, b = f"sw{tag}a", f"sw{tag}b"
    ip = ("10.77.%d.1" % x, "10.77.%d.2" % x)
    steps = [
        ["ip", "netns", "add", a],
        ["ip", "netns", "add", b],
        ["ip", "link", "add", f"v{tag}a", "type", "veth", "peer", "name", f"v{tag}b"],
        ["ip", "link", "set", f"v{tag}a", "netns", a],
        ["ip", "link", "set", f"v{tag}b", "netns", b],
        ["ip", "-n", a, "addr", "add", f"{ip[0]}/24", "dev", f"v{tag}a"],
        ["ip", "-n", b, "addr", "add", f"{ip[1]}/24", "dev", f"v{tag}b"],
        *(
            ["ip", "-n", ns, "link", "set", dev, "up"]
            for ns, dev in ((a, f"v{tag}a"), (b, f"v{tag}b"), (a, "lo"), (b, "lo"))
        ),
    ]
    try:
        for step in steps:
            subprocess.run(step, check=True, capture_output=True)
        yield a, b, ip[0], ip[1]
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


@pytest.mark.slow
def test_a_lockstep_run_across_two_network_namespaces_is_the_single_host_run(tmp_path: Path) -> None:
    """Vehicles in one namespace, agents, harness and recorder in the other: two hosts as far as
    the network goes (the test makes them, and removes them)."""
    why = _can_make_namespaces()
    if why:
        pytest.fail(f"this test makes network namespaces and cannot here: {why}")
    with _namespaces() as (ns_harness, ns_air, ip_harness, ip_air):
        hosts = _hosts_file(tmp_path, ip_harness, 7447, ip_air, 7448, 21000)
        with _worker(hosts, tmp_path / "worker-logs", ("ip", "netns", "exec", ns_air)):
            _run(hosts, tmp_path / "netns.mcap", ("ip", "netns", "exec", ns_harness))


# ----------------------------------------------------------------------------- TLS and access control
def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def _certificates(tmp: Path, ips: tuple[str, ...]) -> Path:
    """A CA, the members' certificate (CN swarm-host, for ``ips``), and two a stranger might hold:
    one of the CA with another name, and a self-signed one."""
    d = tmp / "pki"
    d.mkdir()
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl(
        "req", "-x509", *ec, "-keyout", str(d / "ca.key"), "-out", str(d / "ca.pem"), "-days", "2", "-subj", "/CN=ca"
    )
    (d / "ext.cnf").write_text(
        f"subjectAltName={','.join(f'IP:{ip}' for ip in ips)}\nbasicConstraints=CA:FALSE\n"
        "extendedKeyUsage=serverAuth,clientAuth\n"
    )
    for name, cn in (("host", "swarm-host"), ("intruder", "intruder")):
        _openssl("req", *ec, "-keyout", str(d / f"{name}.key"), "-out", str(d / f"{name}.csr"), "-subj", f"/CN={cn}")
        _openssl(
            "x509",
            "-req",
            "-in",
            str(d / f"{name}.csr"),
            "-CA",
            str(d / "ca.pem"),
            "-CAkey",
            str(d / "ca.key"),
            "-CAcreateserial",
            "-out",
            str(d / f"{name}.pem"),
            "-days",
            "2",
            "-extfile",
            str(d / "ext.cnf"),
        )
    _openssl(
        "req",
        "-x509",
        *ec,
        "-keyout",
        str(d / "self.key"),
        "-out",
        str(d / "self.pem"),
        "-days",
        "2",
        "-subj",
        "/CN=swarm-host",
    )
    return d


STRANGER = """
import json, sys, time, zenoh
pki, endpoint, key = sys.argv[1], sys.argv[2], sys.argv[3]
def conf(scheme, cert):
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([endpoint.replace("tls/", scheme + "/")]))
    c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(pki + "/ca.pem"))
    if cert:
        c.insert_json5("transport/link/tls/enable_mtls", "true")
        c.insert_json5("transport/link/tls/connect_private_key", json.dumps(f"{pki}/{cert}.key"))
        c.insert_json5("transport/link/tls/connect_certificate", json.dumps(f"{pki}/{cert}.pem"))
    return c
def tries(scheme, cert):
    try:
        zenoh.open(conf(scheme, cert)).close()
        return "opened"
    except zenoh.ZError:
        return "refused"
out, deadline = {}, time.monotonic() + 60
while time.monotonic() < deadline:
    try:
        s = zenoh.open(conf("tls", "intruder"))
        break
    except zenoh.ZError:
        time.sleep(0.2)
else:
    sys.exit("the harness's router never came up")
sent = 0
for _ in range(300):
    s.put(key, b"garbage")
    sent += 1
    time.sleep(0.01)
s.close()
print(json.dumps({
    "intruder_sent": sent,
    "tcp": tries("tcp", None),
    "no_certificate": tries("tls", None),
    "self_signed": tries("tls", "self"),
}))
"""


@pytest.mark.slow
def test_across_namespaces_with_tls_a_strangers_session_is_refused(tmp_path: Path) -> None:
    """The hosts' links use TLS with client certificates and access control: a stranger on the
    network is refused without a certificate of the CA, and one of the CA with another name
    publishes into nothing; the run equals the single-host run and its harness refused nothing."""
    why = _can_make_namespaces() or ("" if shutil.which("openssl") else "needs openssl")
    if why:
        pytest.fail(f"this test makes network namespaces and certificates and cannot here: {why}")
    with _namespaces() as (ns_harness, ns_air, ip_harness, ip_air):
        pki = _certificates(tmp_path, (ip_harness, ip_air))
        hosts = _hosts_file(tmp_path, ip_harness, 7447, ip_air, 7448, 21000)
        hosts.write_text(
            hosts.read_text()
            + '\n[tls]\nca = "pki/ca.pem"\ncertificate = "pki/host.pem"\nprivate_key = "pki/host.key"\n'
            + 'common_names = ["swarm-host"]\n'
        )
        script = tmp_path / "stranger.py"
        script.write_text(STRANGER)
        stranger_argv = ["ip", "netns", "exec", ns_air, sys.executable, str(script), str(pki)]
        stranger_argv += [f"tls/{ip_harness}:7447", "swarm/pace2/agent/0/state"]
        with _worker(hosts, tmp_path / "worker-logs", ("ip", "netns", "exec", ns_air)):
            stranger = subprocess.Popen(stranger_argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                out = tmp_path / "tls.mcap"
                _run(hosts, out, ("ip", "netns", "exec", ns_harness))
                found, err = stranger.communicate(timeout=120)
            finally:
                stranger.kill()
                stranger.wait()
    assert stranger.returncode == 0, err[-1500:]
    seen = json.loads(found)
    assert seen == {"intruder_sent": 300, "tcp": "refused", "no_certificate": "refused", "self_signed": "refused"}
    with Recording(out) as rec:
        assert json.loads(rec.metadata()["summary"]["refused_bus_messages"]) == {}
