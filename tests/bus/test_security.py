"""The bus between hosts: TLS with certificates made here, user/password, and access control on the query
path (an arm goal from a read-only user is refused). Real Zenoh sessions on loopback throughout."""
from __future__ import annotations

import shutil
import subprocess
import time

import pytest

from bus import topics
from bus.messages import ArmGoal, ArmGoalResult, JointState
from bus.node import BusTimeout, Node
from bus.rendezvous import BusStartError
from bus.session import AuthConfig, BusConfig, TlsConfig


def _openssl(*args: str, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def _make_ca(d, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", f"/CN={name}",
             "-keyout", f"{name}.key", "-out", f"{name}.pem", cwd=d)


@pytest.fixture
def certs(tmp_path):
    """A CA, a server certificate for 127.0.0.1 signed by it, and an unrelated second CA."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    _make_ca(tmp_path, "ca")
    _make_ca(tmp_path, "other_ca")
    (tmp_path / "san.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=127.0.0.1", "-keyout", "server.key",
             "-out", "server.csr", cwd=tmp_path)
    _openssl("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-days", "2", "-extfile", "san.cnf", "-out", "server.pem", cwd=tmp_path)
    return tmp_path


def _exchange(a: Node, b: Node) -> list:
    got: list = []
    b.subscribe(topics.ARM_JOINT_STATE, got.append)
    pub = a.publisher(topics.ARM_JOINT_STATE)
    deadline = time.monotonic() + 10
    while not got and time.monotonic() < deadline:
        pub.put(JointState(stamp_ns=7, position=[0.0] * 6))
        time.sleep(0.05)
    return got


def test_tls_hub_with_a_certificate_made_here(certs):
    hub_cfg = BusConfig(robot="tls", hub="tls/127.0.0.1:0", listen=[],
                        tls=TlsConfig(root_ca_certificate=str(certs / "ca.pem"),
                                      listen_certificate=str(certs / "server.pem"),
                                      listen_private_key=str(certs / "server.key")))
    hub = Node("drivers", hub_cfg, role="hub").open()
    try:
        assert hub.bus.hub.startswith("tls/127.0.0.1:") and not hub.bus.hub.endswith(":0")
        member_cfg = BusConfig(robot="tls", hub=hub.bus.hub, listen=[],
                               tls=TlsConfig(root_ca_certificate=str(certs / "ca.pem")))
        with Node("pipeline", member_cfg) as member:
            assert _exchange(hub, member), "no message over TLS"
        stranger = BusConfig(robot="tls", hub=hub.bus.hub, listen=[], connect_timeout_s=1.0,
                             tls=TlsConfig(root_ca_certificate=str(certs / "other_ca.pem")))
        with pytest.raises(BusStartError, match="cannot join the hub"):
            Node("intruder", stranger).open()
    finally:
        hub.close()


def test_an_arm_goal_from_a_read_only_user_is_refused(tmp_path):
    """ACL on the query path: `planner` may send arm goals (query) and get the reply; `viewer` may only
    subscribe, so its goal never reaches the drivers; a wrong password cannot even join."""
    users = tmp_path / "users.txt"
    users.write_text("planner:plannerpw\nviewer:viewerpw\n")
    goal_key = "blightscout/*/drivers/arm/goal"
    acl = {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "goals", "messages": ["query", "reply"], "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": [goal_key]},
            {"id": "read", "messages": ["declare_subscriber", "put", "liveliness_token"],
             "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": ["blightscout/**"]},
        ],
        "subjects": [{"id": "planner", "usernames": ["planner"]}, {"id": "viewer", "usernames": ["viewer"]}],
        "policies": [{"rules": ["goals", "read"], "subjects": ["planner"]},
                     {"rules": ["read"], "subjects": ["viewer"]}],
    }
    served: list[str] = []
    drivers = Node("drivers", BusConfig(robot="acl", mode="router", hub="tcp/127.0.0.1:0", listen=[],
                                        auth=AuthConfig(dictionary_file=str(users)), access_control=acl),
                   role="hub").open()

    def on_goal(goal: ArmGoal) -> ArmGoalResult:
        served.append(goal.goal_id)
        return ArmGoalResult(goal_id=goal.goal_id, ok=True, message="moved")

    drivers.serve(topics.ARM_GOAL, on_goal)

    def client(user: str, pw: str, **kw) -> BusConfig:
        return BusConfig(robot="acl", mode="client", hub=drivers.bus.hub, listen=[],
                         auth=AuthConfig(user=user, password=pw), **kw)

    try:
        with Node("planner", client("planner", "plannerpw")) as planner, \
                Node("viewer", client("viewer", "viewerpw")) as viewer:
            deadline = time.monotonic() + 10
            while True:
                try:
                    reply = planner.request(topics.ARM_GOAL, ArmGoal(goal_id="from-planner"), timeout_s=1.0)
                    break
                except BusTimeout:
                    assert time.monotonic() < deadline, "the planner's goal was never answered"
            assert reply.ok and reply.goal_id == "from-planner"
            with pytest.raises(BusTimeout):
                viewer.request(topics.ARM_GOAL, ArmGoal(goal_id="from-viewer"), timeout_s=1.5)
            assert "from-viewer" not in served and "from-planner" in served
        with pytest.raises(BusStartError, match="refused this session"):
            Node("planner", client("planner", "wrong", connect_timeout_s=1.0)).open()
    finally:
        drivers.close()
