"""Zenoh beyond loopback: an insecure config is refused, and docs/zenoh-lab.json5 works as
written: a lab CA and certificates made here (the `cryptography` package), the console and
its vehicles on loopback with free ports, multicast scouting off. Who may say what."""

from __future__ import annotations

import datetime
import ipaddress
import json
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.bridge import endpoint_is_local, require_secure, session_config
from covcon.server.cli import main
from covcon.server.ros2 import _msgs
from covcon.server.ros2 import _rmw_zenoh as _rz
from covcon.server.vehicle import VirtualAgent

from .conftest import ROOT, SMALL, free_port, settings, wait_for

pytestmark = pytest.mark.slow  # Zenoh sessions with TLS (not in scripts/test --quick)

LAB = ROOT / "docs" / "zenoh-lab.json5"
VEHICLE = ROOT / "docs" / "zenoh-vehicle.json5"
FORGED = 10**9  # the seq of every forged message: never reached by a real stream
CONSOLE = "covcon-console"  # the console's certificate's common name in the lab file


# --- certificates -----------------------------------------------------------------------
def _cert(cn: str, key, issuer: x509.Certificate | None, issuer_key, ca: bool = False):
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])
    b = (x509.CertificateBuilder().subject_name(name)
         .issuer_name(issuer.subject if issuer else name).public_key(key.public_key())
         .serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=1))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if ca:
        b = b.add_extension(x509.KeyUsage(
            digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
            key_encipherment=False, data_encipherment=False, key_agreement=False,
            encipher_only=False, decipher_only=False), critical=True)
    else:
        b = b.add_extension(x509.ExtendedKeyUsage(
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
    if cn == CONSOLE:  # dialled at localhost; a vehicle's certificate names no host
        b = b.add_extension(x509.SubjectAlternativeName([
            x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
            critical=False)
    return b.sign(issuer_key, hashes.SHA256())


def make_pki(d: Path, names: list[str], ca_name: str = "lab-ca") -> None:
    """``<ca_name>.pem`` and ``<name>.pem`` / ``<name>.key`` (CN = name) signed by it."""
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _cert(ca_name, ca_key, None, ca_key, ca=True)
    (d / f"{ca_name}.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for n in names:
        key = ec.generate_private_key(ec.SECP256R1())
        (d / f"{n}.pem").write_bytes(_cert(n, key, ca, ca_key).public_bytes(
            serialization.Encoding.PEM))
        (d / f"{n}.key").write_bytes(key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption()))


def substituted(path: Path, out: Path, pairs: dict[str, str]) -> Path:
    """``path`` with each key replaced (it must be there: the file's shape is tested too)."""
    text = path.read_text()
    for old, new in pairs.items():
        assert old in text, f"{path.name} no longer has {old!r}"
        text = text.replace(old, new)
    out.write_text(text)
    return out


# --- the refusal --------------------------------------------------------------------------
@pytest.mark.parametrize("endpoint,local", [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.0.0.2:7447", True), ("tcp/[::1]:7447", True),
    ("tls/localhost:7447", True), ("tcp/127.0.0.1:7447#iface=lo", True),
    ("unixsock-stream//run/covcon.sock", True), ("tcp/0.0.0.0:7447", False),
    ("tcp/[::]:7447", False), ("tls/192.168.1.10:7447", False), ("udp/lab-host:7447", False),
    ("serial//dev/ttyUSB0", False)])
def test_endpoints_beyond_loopback_are_told_apart(endpoint, local):
    assert endpoint_is_local(endpoint) is local


ACL = {"enabled": True, "default_permission": "deny", "rules": [
    {"id": "r", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
     "key_exprs": ["covcon/lab/agents/ugv1/pose"]}],
    "subjects": [{"id": "s", "usernames": ["ugv1"]}], "policies": [{"rules": ["r"],
                                                                   "subjects": ["s"]}]}
USRPWD = {"transport": {"auth": {"usrpwd": {"dictionary_file": "/etc/covcon/users.txt"}}}}
MTLS = {"transport": {"link": {"tls": {"root_ca_certificate": "/etc/covcon/ca.pem",
                                       "enable_mtls": True}}}}
QUIET = {"scouting": {"multicast": {"enabled": False}}}


@pytest.mark.parametrize("body,refused", [
    ({**QUIET, "listen": {"endpoints": ["tcp/127.0.0.1:7447"]}}, None),
    # a file without endpoints gets --zenoh-listen (loopback here), not Zenoh's tcp/[::]:0
    (QUIET, None),
    ({"listen": {"endpoints": ["tcp/127.0.0.1:7447"]}}, "multicast scouting on"),
    ({**QUIET, "listen": {"endpoints": {"peer": ["tcp/0.0.0.0:7447"]}}},
     "listens on tcp/0.0.0.0:7447"),
    ({**QUIET, "connect": {"endpoints": ["tcp/10.0.0.2:7447"]}}, "connects to tcp/10.0.0.2"),
    ({**QUIET, **USRPWD, "listen": {"endpoints": ["tcp/0.0.0.0:7447"]}}, "access control"),
    ({**QUIET, "listen": {"endpoints": ["tcp/0.0.0.0:7447"]}, "access_control": ACL},
     "without authentication"),
    ({**QUIET, **USRPWD, "listen": {"endpoints": ["tcp/0.0.0.0:7447"]},
      "access_control": {**ACL, "default_permission": "allow"}}, "access control"),
    ({**QUIET, **USRPWD, "listen": {"endpoints": ["tcp/0.0.0.0:7447"]}, "access_control":
      ACL}, None),
    ({**QUIET, **MTLS, "listen": {"endpoints": ["tls/0.0.0.0:7447"]}, "access_control": ACL},
     None),
    # client certificates guard TLS links only: a plain TCP listener beside it would not
    ({**QUIET, **MTLS, "listen": {"endpoints": ["tls/0.0.0.0:7447", "tcp/0.0.0.0:7448"]},
      "access_control": ACL}, "without authentication"),
    ({**MTLS, "listen": {"endpoints": ["tls/0.0.0.0:7447"]}, "access_control": ACL},
     "without authentication"),  # multicast scouting: autoconnect over any protocol
], ids=["loopback", "file-gets-listen", "multicast", "mode-dependent", "connect", "no-acl",
        "no-auth", "acl-allow", "usrpwd-acl", "mtls-acl", "mtls-plus-tcp", "mtls-multicast"])
def test_a_config_reachable_beyond_loopback_needs_authentication_and_deny_by_default(
        tmp_path, body, refused):
    path = tmp_path / "z.json5"
    path.write_text(json.dumps(body))
    cfg = session_config(listen=["tcp/127.0.0.1:7447"], config_file=path)
    if refused is None:
        require_secure(cfg)
    else:
        with pytest.raises(ValueError, match=refused) as exc:
            require_secure(cfg)
        assert "\n" not in str(exc.value)


def test_the_lab_files_parse_and_the_lab_file_passes_the_check():
    cfg = session_config(config_file=LAB)
    require_secure(cfg)
    body = json.loads(str(cfg))
    assert body["mode"] == "peer" and body["listen"]["endpoints"] == ["tls/0.0.0.0:7447"]
    assert body["scouting"]["multicast"]["enabled"] is False
    assert body["transport"]["link"]["tx"]["lease"] <= 1000
    vehicle = json.loads(str(zenoh.Config.from_file(str(VEHICLE))))
    assert vehicle["mode"] == "client" and vehicle["transport"]["link"]["tls"]["enable_mtls"]


@pytest.mark.parametrize("flags", [["--zenoh-listen", "tcp/0.0.0.0:{port}"],
                                   ["--zenoh-config", "{open}"]])
def test_covcon_serve_refuses_an_open_zenoh_peer_in_one_line(tmp_path, capsys, flags):
    port = free_port()
    open_file = tmp_path / "open.json5"
    open_file.write_text(json.dumps({**QUIET, "listen": {"endpoints": [f"tcp/[::]:{port}"]}}))
    argv = [f.format(port=port, open=open_file) for f in flags]
    assert main(["serve", "--no-viser", "--db", str(tmp_path / "c.sqlite"), "--port",
                 str(free_port()), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covcon: error: the Zenoh peer is reachable beyond loopback")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "c.sqlite").exists()  # refused before anything started


def test_the_bridge_itself_refuses_and_never_listens(tmp_path):
    port = free_port()
    app = create_app(settings(tmp_path, zenoh=True, zenoh_listen=f"tcp/0.0.0.0:{port}"))
    with pytest.raises(RuntimeError, match="beyond loopback"), TestClient(app):
        pass
    with socket.socket() as s:  # the port is still free: nothing listened on it
        s.bind(("0.0.0.0", port))


# --- the lab file at work --------------------------------------------------------------
@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    make_pki(d, [CONSOLE, "ugv1", "ugv2", "tb1", "cf1"])
    (d / "console.pem").write_bytes((d / f"{CONSOLE}.pem").read_bytes())
    (d / "console.key").write_bytes((d / f"{CONSOLE}.key").read_bytes())
    rogue = d / "rogue"
    rogue.mkdir()
    make_pki(rogue, ["ugv1"], ca_name="rogue-ca")  # the right name, the wrong CA
    return d


def vehicle_config(pki: Path, endpoint: str, name: str, certs: Path | None = None) -> Path:
    """docs/zenoh-vehicle.json5 for ``name`` (its certificate from ``certs``, default the
    lab's), dialling ``endpoint``, trusting the lab CA."""
    certs = certs or pki
    return substituted(VEHICLE, certs / f"{name}.json5", {
        "tls/console.lab:7447": endpoint, "/etc/covcon/lab-ca.pem": str(pki / "lab-ca.pem"),
        "/etc/covcon/ugv1.pem": str(certs / f"{name}.pem"),
        "/etc/covcon/ugv1.key": str(certs / f"{name}.key")})


def lab_scenario() -> dict:
    sc = json.loads(json.dumps(SMALL))
    for a, aid in zip(sc["agents"], ("a0", "a1", "ugv1", "ugv2"), strict=True):
        a["id"] = aid
        if aid.startswith("ugv"):
            a["source"] = "external"
    # the lab file's two ROS 2 vehicles: tb1 on rmw_zenoh, cf1 through zenoh-bridge-ros2dds
    sc["agents"] += [
        {"id": "tb1", "model": "unicycle", "p": [2.0, 8.0],
         "ros2": {"namespace": "/tb1", "profile": "twist"}},
        {"id": "cf1", "model": "single", "p": [8.0, 8.0],
         "ros2": {"namespace": "/cf1", "profile": "crazyswarm2", "dialect": "ros2dds"}}]
    return sc


@pytest.fixture(scope="module")
def lab(pki, tmp_path_factory):
    """A console on docs/zenoh-lab.json5 (its endpoint and certificate paths substituted),
    a running run of fleet ``lab`` with ugv1 and ugv2 external: (client, endpoint, run id)."""
    tmp = tmp_path_factory.mktemp("lab")
    endpoint = f"tls/localhost:{free_port()}"
    conf = substituted(LAB, tmp / "lab.json5", {"tls/0.0.0.0:7447": endpoint,
                                                "/etc/covcon/": f"{pki}/"})
    app = create_app(settings(tmp, zenoh=True, zenoh_config=conf))
    with TestClient(app) as client:
        r = client.post("/api/runs", json={"scenario": lab_scenario(), "fleet": "lab",
                                           "start": True})
        assert r.status_code == 201, r.text
        yield client, endpoint, r.json()["id"]


def zinfo(client):
    return client.get("/api/config").json()["zenoh"]


def agent_state(client, rid, aid):
    return next(a for a in client.get(f"/api/runs/{rid}/state").json()["agents"]
                if a["id"] == aid)


def pose(seq, p):
    return json.dumps({"seq": seq, "t": time.time(), "p": [p[0], p[1], 0.0], "yaw": 0.0})


def forged_cmd() -> str:
    return json.dumps({"seq": FORGED, "t": time.time(), "step": FORGED, "run_t": 1e6,
                       "epoch": 0, "mode": "track", "target": [9.0, 9.0, 0.0], "u": [9.0, 9.0],
                       "u_kind": "acceleration", "v_max": 9.0})


class Collector:
    def __init__(self, session, key, raw=False):
        self.items: list = []
        self.sub = session.declare_subscriber(key, lambda s: self.items.append(
            s.payload.to_bytes() if raw else json.loads(s.payload.to_bytes())))


def open_session(path: Path) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_file(str(path)))


def test_a_peer_without_a_lab_certificate_cannot_connect_or_publish(lab, pki):
    client, endpoint, rid = lab
    no_cert = zenoh.Config.from_file(str(vehicle_config(pki, endpoint, "ugv1")))
    for key in ("connect_certificate", "connect_private_key"):
        no_cert.insert_json5(f"transport/link/tls/{key}", "null")
    rogue = zenoh.Config.from_file(str(vehicle_config(pki, endpoint, "ugv1",
                                                      certs=pki / "rogue")))
    plain = session_config(connect=[endpoint.replace("tls/", "tcp/")], mode="client")
    for cfg in (no_cert, rogue, plain):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(cfg)
    # a peer opens without a link and tries anyway: nothing arrives
    before = zinfo(client)["counters"]
    no_cert.insert_json5("mode", '"peer"')
    no_cert.insert_json5("listen/endpoints", "[]")
    peer = zenoh.open(no_cert)
    try:
        for k in range(10):
            peer.put("covcon/lab/agents/ugv1/pose", pose(FORGED + k, (9.0, 9.0)))
            time.sleep(0.02)
        assert list(peer.info.peers_zid()) == [] and list(peer.info.routers_zid()) == []
    finally:
        peer.close()
    after = zinfo(client)["counters"]
    assert {k: v for k, v in after.items() if "rejected" in k or k == "accepted"} == \
        {k: v for k, v in before.items() if "rejected" in k or k == "accepted"}
    assert agent_state(client, rid, "ugv1")["p"] != [9.0, 9.0]


def test_a_vehicle_speaks_only_for_itself(lab, pki):
    """ugv1 (two sessions, one identity) puts its pose, forges ugv2's pose, token and cmd,
    and listens to ugv2's cmd; ugv2 puts its own pose and listens to its cmd."""
    client, endpoint, rid = lab
    a = open_session(vehicle_config(pki, endpoint, "ugv1"))
    a_ears = open_session(vehicle_config(pki, endpoint, "ugv1"))
    b = open_session(vehicle_config(pki, endpoint, "ugv2"))
    try:
        b_cmds = Collector(b, "covcon/lab/agents/ugv2/cmd")
        eavesdrop = Collector(a_ears, "covcon/lab/agents/ugv2/cmd")
        states = Collector(a_ears, "covcon/lab/agents/*/state")  # not a vehicle's to read
        world = Collector(a_ears, "covcon/lab/world")  # a vehicle's to read
        token = a.liveliness().declare_token("covcon/lab/alive/ugv2")
        own_token = a.liveliness().declare_token("covcon/lab/alive/ugv1")
        for k in range(10):
            b.put("covcon/lab/agents/ugv2/pose", pose(k, (4.0, 4.0)))
            time.sleep(0.02)
        wait_for(lambda: agent_state(client, rid, "ugv2")["p"] == [4.0, 4.0], timeout=5)
        pubs = {key: a.declare_publisher(f"covcon/lab/agents/{key}")
                for key in ("ugv1/pose", "ugv2/pose", "ugv2/cmd")}
        t_end = time.time() + 1.0
        k = 0
        while time.time() < t_end:
            pubs["ugv1/pose"].put(pose(k, (6.0, 6.5)))
            pubs["ugv2/pose"].put(pose(FORGED + k, (9.0, 9.0)))
            pubs["ugv2/cmd"].put(forged_cmd())
            k += 1
            time.sleep(0.02)
        time.sleep(0.2)  # what A forged had time to arrive, if it could
        wait_for(lambda: agent_state(client, rid, "ugv1")["p"] == [6.0, 6.5]
                 and len(b_cmds.items) >= 10 and world.items, timeout=30)
        ugv1, ugv2 = agent_state(client, rid, "ugv1"), agent_state(client, rid, "ugv2")
        assert ugv1["p"] == [6.0, 6.5] and ugv1["last_seen"] is not None  # its own: taken
        assert ugv2["p"] == [4.0, 4.0]  # A's (newer seq, inside the field) never arrived
        seen = zinfo(client)["fleets"]["lab"]
        assert seen["agents"]["ugv2"]["seq"] < FORGED and seen["alive"] == ["ugv1"]
        assert len(b_cmds.items) >= 10 and all(c["seq"] < FORGED for c in b_cmds.items)
        assert eavesdrop.items == [] and states.items == []
        assert world.items and world.items[-1]["run_id"] == rid
        reply = next(iter(a.get("covcon/lab/scenario", timeout=2.0))).ok
        assert json.loads(reply.payload.to_bytes())["run_id"] == rid
        token.undeclare()
        own_token.undeclare()
    finally:
        for s in (a, a_ears, b):
            s.close()


def _odometry(x: float, y: float) -> bytes:
    t = time.time()
    return _msgs.encode("nav_msgs/msg/Odometry", {
        "header": {"stamp": {"sec": int(t), "nanosec": int(t % 1 * 1e9)}, "frame_id": "map"},
        "pose": {"pose": {"position": {"x": x, "y": y}, "orientation": {"w": 1.0}}}})


def _pose_stamped(x: float, y: float) -> bytes:
    t = time.time()
    return _msgs.encode("geometry_msgs/msg/PoseStamped", {
        "header": {"stamp": {"sec": int(t), "nanosec": int(t % 1 * 1e9)}, "frame_id": "map"},
        "pose": {"position": {"x": x, "y": y}, "orientation": {"w": 1.0}}})


def test_a_ros_vehicle_puts_only_its_own_pose_and_reads_only_its_own_commands(lab, pki):
    """The lab file's ROS 2 rules: tb1 (rmw_zenoh) moves itself and sees the console's node
    in the graph, but its forged pose for cf1 never arrives and cf1's commands never reach
    it; cf1 (ros2dds keys) moves itself and gets its commands."""
    client, endpoint, rid = lab
    tb1 = open_session(vehicle_config(pki, endpoint, "tb1"))
    cf1 = open_session(vehicle_config(pki, endpoint, "cf1"))
    try:
        odom_key = _rz.data_key(0, "/tb1/odom", _rz.dds_type_name("nav_msgs/msg/Odometry"),
                                _msgs.type_hash("nav_msgs/msg/Odometry"))
        graph: list[str] = []
        sub = tb1.liveliness().declare_subscriber(
            "@ros2_lv/0/**", lambda s: graph.append(str(s.key_expr)), history=True)
        own_cmds = Collector(cf1, "cf1/cmd_velocity_world", raw=True)
        eavesdrop = Collector(tb1, "cf1/cmd_velocity_world", raw=True)
        tb1_cmds = Collector(tb1, "0/tb1/cmd_vel/**", raw=True)
        t_end = time.time() + 30.0

        def moved() -> bool:
            tb1.put(odom_key, _odometry(3.0, 7.0))
            tb1.put("cf1/pose", _pose_stamped(9.5, 9.5))  # forged: denied
            cf1.put("cf1/pose", _pose_stamped(7.0, 7.5))
            time.sleep(0.02)
            return (agent_state(client, rid, "tb1")["p"] == [3.0, 7.0]
                    and agent_state(client, rid, "cf1")["p"] == [7.0, 7.5]
                    and len(own_cmds.items) >= 10 and len(tb1_cmds.items) >= 10
                    and any("%covcon" in k or "/covcon/" in k for k in graph))

        while not moved():
            assert time.time() < t_end, "the ROS vehicles' own traffic did not get through"
        for _ in range(25):  # more forgeries, then look again
            tb1.put("cf1/pose", _pose_stamped(9.5, 9.5))
            time.sleep(0.02)
        time.sleep(0.2)
        assert agent_state(client, rid, "cf1")["p"] == [7.0, 7.5]
        assert eavesdrop.items == []
        sub.undeclare()
    finally:
        for s in (tb1, cf1):
            s.close()


def test_the_consoles_identity_may_do_what_the_console_does(lab, pki):
    client, endpoint, rid = lab
    console = open_session(vehicle_config(pki, endpoint, CONSOLE))
    ugv1 = open_session(vehicle_config(pki, endpoint, "ugv1"))
    try:
        poses = Collector(console, "covcon/lab/agents/*/pose")
        cmds = Collector(ugv1, "covcon/lab/agents/ugv1/cmd")
        time.sleep(0.2)
        for k in range(5):
            ugv1.put("covcon/lab/agents/ugv1/pose", pose(100 + k, (5.0, 5.0)))
            console.put("covcon/lab/agents/ugv1/cmd", forged_cmd())
            time.sleep(0.05)
        wait_for(lambda: poses.items and any(c["seq"] == FORGED for c in cmds.items))
    finally:
        console.close()
        ugv1.close()


def test_covcon_agent_runs_on_the_vehicle_config(lab, pki):
    client, endpoint, rid = lab
    v = VirtualAgent("lab", "ugv2", "double", config_file=str(
        vehicle_config(pki, endpoint, "ugv2")), scenario_timeout=5.0)
    stop = threading.Event()
    th = threading.Thread(target=v.run, args=(stop,), daemon=True)
    th.start()
    try:
        def fresh():
            seen = zinfo(client)["fleets"]["lab"]
            return "ugv2" in seen["alive"] and seen["agents"].get("ugv2", {}).get("age", 9) < 0.5
        wait_for(fresh, timeout=5)  # only this agent puts ugv2's pose now
        wait_for(lambda: v.cmd_gate.accepted >= 5, timeout=5)
    finally:
        stop.set()
        th.join(5)
        v.close()


def test_covcon_swarm_gives_each_agent_its_own_identity(lab, pki, monkeypatch):
    """``{id}`` in --zenoh-config: the swarm asks for the scenario as the first vehicle it
    has a file for, and starts each agent on its own (the agents' processes recorded)."""
    client, endpoint, rid = lab
    for aid in ("ugv1", "ugv2"):
        vehicle_config(pki, endpoint, aid).rename(pki / f"swarm-{aid}.json5")
    started: list[list[str]] = []

    class Done:
        returncode = 0

        def __init__(self, cmd, **kw):
            started.append(cmd)

        def poll(self):
            return 0

    monkeypatch.setattr(subprocess, "Popen", Done)
    assert main(["swarm", "--fleet", "lab", "--count", "2", "--zenoh-config",
                 str(pki / "swarm-{id}.json5")]) == 0
    configs = {c[c.index("--id") + 1]: c[c.index("--zenoh-config") + 1] for c in started}
    assert configs == {aid: str(pki / f"swarm-{aid}.json5") for aid in ("ugv1", "ugv2")}
    assert main(["swarm", "--fleet", "lab", "--count", "2", "--zenoh-config",
                 str(pki / "none-{id}.json5")]) == 2


def test_user_and_password_instead_of_certificates(tmp_path):
    """The lab file's rules on a plain TCP endpoint with a user dictionary and subjects by
    usernames (the variant its last note describes)."""
    body = json.loads(str(session_config(config_file=LAB)))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    (tmp_path / "users.txt").write_text("ugv1:ugv1-secret-1234\nugv2:ugv2-secret-5678\n")
    body["listen"]["endpoints"] = [endpoint]
    body["transport"]["link"]["protocols"] = None
    body["transport"]["link"]["tls"] = {}
    body["transport"]["auth"]["usrpwd"]["dictionary_file"] = str(tmp_path / "users.txt")
    for s in body["access_control"]["subjects"]:
        s["usernames"] = s.pop("cert_common_names")
    (tmp_path / "lab.json").write_text(json.dumps(body))

    def vehicle(user: str | None, password: str | None = None) -> zenoh.Session:
        cfg = session_config(connect=[endpoint], mode="client")
        if user:
            cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user,
                                                                  "password": password}))
        return zenoh.open(cfg)

    app = create_app(settings(tmp_path, zenoh=True, zenoh_config=tmp_path / "lab.json"))
    with TestClient(app) as client:
        rid = client.post("/api/runs", json={"scenario": lab_scenario(), "fleet": "lab",
                                             "start": True}).json()["id"]
        for user, password in ((None, None), ("ugv1", "wrong"), ("ugv3", "ugv1-secret-1234")):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                vehicle(user, password)
        a = vehicle("ugv1", "ugv1-secret-1234")
        try:
            for k in range(20):
                a.put("covcon/lab/agents/ugv1/pose", pose(k, (6.0, 6.5)))
                a.put("covcon/lab/agents/ugv2/pose", pose(FORGED + k, (9.0, 9.0)))
                time.sleep(0.02)
            wait_for(lambda: agent_state(client, rid, "ugv1")["p"] == [6.0, 6.5], timeout=5)
            assert "ugv2" not in zinfo(client)["fleets"]["lab"]["agents"]
        finally:
            a.close()
