"""Security: logins and key ownership on the router (agpf up --secure, agpf secure-config), the shipped TLS
configs, and nothing listening beyond loopback by default. Every session here stays on 127.0.0.1."""

import json
import os
import shutil
import stat
import subprocess
import time
from pathlib import Path

import pytest

from runtime.bus import ZenohBus, zenoh_config
from runtime.security import OWNERS, USERS, write_configs
from tests.harness import ROOT, free_port, run_cli


@pytest.fixture
def secured(tmp_path):
    """A router with logins and key ownership, and a logged-in session per user: (sessions, endpoint, paths)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    paths = write_configs(tmp_path / "secure", endpoint)
    router = ZenohBus(zenoh_config(config_file=paths["router"]))
    sessions = {u: ZenohBus(zenoh_config(config_file=paths[u])) for u in ("planner_local", "vehicle_sim",
                                                                           "sensor_sim", "tool")}
    yield sessions, endpoint, paths
    for s in sessions.values():
        s.close()
    router.close()


def _heard(listener: ZenohBus, key: str, put, wait_s: float = 0.5) -> bool:
    got = []
    listener.subscribe_raw(key, lambda k, data, enc: got.append(data))
    time.sleep(0.3)
    put()
    time.sleep(wait_s)
    return bool(got)


def test_only_planner_local_may_send_setpoints(secured):
    sessions, _, _ = secured
    listener = sessions["vehicle_sim"]
    key = "agpf/uav0/cmd/setpoint"
    assert _heard(listener, key, lambda: sessions["planner_local"].put_raw(key, b'{"from": "planner_local"}'))
    listener2 = ZenohBus(zenoh_config(config_file=secured[2]["recorder"]))
    try:
        for user in ("tool", "sensor_sim"):
            assert not _heard(listener2, key, lambda: sessions[user].put_raw(key, b'{"from": "intruder"}')), user
    finally:
        listener2.close()


def test_every_owned_key_refuses_the_others_and_goals_are_open_to_logged_in_users(secured):
    sessions, _, _ = secured
    listener = sessions["planner_local"]
    assert not _heard(listener, "agpf/uav0/vehicle/state", lambda: sessions["tool"].put_raw(
        "agpf/uav0/vehicle/state", b"{}"))
    assert _heard(listener, "agpf/uav0/vehicle/state", lambda: sessions["vehicle_sim"].put_raw(
        "agpf/uav0/vehicle/state", b"{}"))
    assert _heard(listener, "agpf/uav0/mission/goal", lambda: sessions["tool"].put_raw(
        "agpf/uav0/mission/goal", b'{"position": [1, 1]}'))
    assert set(OWNERS["agpf/*/cmd/setpoint"]) == {"planner_local"}


def test_a_session_without_login_or_with_a_wrong_password_is_refused(secured, tmp_path):
    _, endpoint, paths = secured
    anonymous = json.loads(paths["tool"].read_text())
    del anonymous["transport"]["auth"]
    anonymous["connect"]["timeout_ms"] = 2000
    (tmp_path / "anonymous.json5").write_text(json.dumps(anonymous))
    with pytest.raises(Exception):
        ZenohBus(zenoh_config(config_file=tmp_path / "anonymous.json5"))
    wrong = json.loads(paths["tool"].read_text())
    wrong["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
    wrong["connect"]["timeout_ms"] = 2000
    (tmp_path / "wrong.json5").write_text(json.dumps(wrong))
    with pytest.raises(Exception):
        ZenohBus(zenoh_config(config_file=tmp_path / "wrong.json5"))


def test_configs_are_private_and_passwords_fresh(tmp_path):
    a = write_configs(tmp_path / "a", "tcp/127.0.0.1:7447")
    b = write_configs(tmp_path / "b", "tcp/127.0.0.1:7447")
    assert stat.S_IMODE(os.stat(tmp_path / "a").st_mode) == 0o700
    for user in USERS:
        assert stat.S_IMODE(os.stat(a[user]).st_mode) == 0o600
    assert a["users"].read_text() != b["users"].read_text()
    lines = a["users"].read_text().split()
    assert len({line.split(":", 1)[1] for line in lines}) == len(USERS)  # one password per user
    code, result, _ = run_cli("secure-config", "--out", tmp_path / "c")
    assert code == 0 and set(result["files"]) >= {"router", "users", *USERS}


def test_defaults_listen_on_loopback_only():
    compose = (ROOT / "compose.yaml").read_text()
    assert "--listen" not in compose.split("zenohd:")[0]  # services connect, they never listen
    for path in [ROOT / "runtime" / "service.py", *(ROOT / "services").glob("*/__main__.py")]:
        code = path.read_text()
        assert "listen=" not in code and "--listen" not in code and '"router"' not in code, path  # clients only
    from agpf.cli import build_parser

    for command in (["up", "--scenario", "map3"], ["echo", "agpf/**"], ["goal", "1,1"], ["router"]):
        args = build_parser().parse_args(command)
        assert getattr(args, "listen", None) in (None, "tcp/127.0.0.1:7447")
        assert getattr(args, "connect", None) in (None, "tcp/127.0.0.1:7447")  # router: links to none by default


def _make_certs(d: Path) -> None:
    """A CA, a router certificate for localhost / 127.0.0.1 and a client certificate (openssl)."""
    def run(*args):
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True)
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=agpf test CA")
    for name, cn in (("router", "localhost"), ("client", "agpf client")):
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}-key.pem", "-out", f"{name}.csr",
            "-subj", f"/CN={cn}")
        (d / f"{name}.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext")


@pytest.mark.slow  # routers over TLS with fresh certificates: make test-heavy
@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl makes the test certificates")
def test_the_shipped_tls_configs_carry_messages_and_refuse_a_client_without_certificate(tmp_path):
    _make_certs(tmp_path)
    port = free_port()

    def config(name: str, **replace) -> Path:
        text = (ROOT / "config" / "zenoh" / name).read_text().replace("/etc/agpf/tls", str(tmp_path))
        for old, new in replace.items():
            text = text.replace(old, new)
        out = tmp_path / name
        out.write_text(text)
        return out

    router = ZenohBus(zenoh_config(config_file=config("tls-router.json5", **{"tls/0.0.0.0:7447":
                                                                              f"tls/127.0.0.1:{port}"})))
    client_conf = config("tls-client.json5", **{"tls/hub.example:7447": f"tls/127.0.0.1:{port}"})
    try:
        a, b = ZenohBus(zenoh_config(config_file=client_conf)), ZenohBus(zenoh_config(config_file=client_conf))
        try:
            assert _heard(b, "agpf/uav0/mission/goal", lambda: a.put_raw("agpf/uav0/mission/goal", b"{}"))
        finally:
            a.close()
            b.close()
        bare = tmp_path / "bare.json5"
        bare.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [f"tls/127.0.0.1:{port}"],
                                                                  "timeout_ms": 2000},
                                    "scouting": {"multicast": {"enabled": False}},
                                    "transport": {"link": {"tls": {"root_ca_certificate": str(tmp_path / "ca.pem")}}}}))
        with pytest.raises(Exception):  # mTLS: no client certificate, no session
            ZenohBus(zenoh_config(config_file=bare))
    finally:
        router.close()


@pytest.mark.slow  # routers over TLS with fresh certificates: make test-heavy
@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl makes the test certificates")
def test_the_shipped_linked_router_config_carries_messages_between_two_routers_over_tls(tmp_path):
    """Two hosts' routers (tls-router.json5, tls-router-linked.json5 on two loopback ports), a client on each: a
    message put on one router's client reaches the other's."""
    _make_certs(tmp_path)
    a_port, b_port = free_port(), free_port()

    def config(name: str, out: str, **replace) -> Path:
        text = (ROOT / "config" / "zenoh" / name).read_text().replace("/etc/agpf/tls", str(tmp_path))
        for old, new in replace.items():
            text = text.replace(old, new)
        (tmp_path / out).write_text(text)
        return tmp_path / out

    router_a = ZenohBus(zenoh_config(config_file=config("tls-router.json5", "a.json5", **{
        "tls/0.0.0.0:7447": f"tls/127.0.0.1:{a_port}"})))
    router_b = ZenohBus(zenoh_config(config_file=config("tls-router-linked.json5", "b.json5", **{
        "tls/0.0.0.0:7447": f"tls/127.0.0.1:{b_port}", "tls/host-a.example:7447": f"tls/localhost:{a_port}"})))
    try:
        on_a = ZenohBus(zenoh_config(config_file=config("tls-client.json5", "ca.json5", **{
            "tls/hub.example:7447": f"tls/localhost:{a_port}"})))
        on_b = ZenohBus(zenoh_config(config_file=config("tls-client.json5", "cb.json5", **{
            "tls/hub.example:7447": f"tls/localhost:{b_port}"})))
        try:
            assert _heard(on_a, "agpf/uav2/plan/local", lambda: on_b.put_raw("agpf/uav2/plan/local", b"{}"))
            assert _heard(on_b, "agpf/uav0/vehicle/state", lambda: on_a.put_raw("agpf/uav0/vehicle/state", b"{}"))
        finally:
            on_a.close()
            on_b.close()
    finally:
        router_b.close()
        router_a.close()


def test_a_tool_cannot_put_events_so_it_cannot_forge_goal_reached(secured):
    sessions, _, _ = secured
    listener = sessions["vehicle_sim"]
    key = "agpf/uav0/event"
    forged = b'{"stamp": 1, "seq": 0, "source": "planner_local", "kind": "GOAL_REACHED", "detail": {}}'
    assert not _heard(listener, key, lambda: sessions["tool"].put_raw(key, forged))
    assert _heard(listener, key, lambda: sessions["planner_local"].put_raw(key, forged))
