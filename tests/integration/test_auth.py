"""Authenticated deployments (docs/deployment.md): user/password and mutual TLS on the Zenoh link. An operator
without credentials cannot move the robot; one with them can."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from experiments.launch import free_port

pytestmark = pytest.mark.integration


def _session(launcher, tmp_path: Path, robot_conf: str, op_conf: str, listen: str, connect: str,
             name: str) -> dict:
    """Run the robot and an operator for a few seconds with these Zenoh configs; the robot's summary."""
    out = tmp_path / name
    out.mkdir()
    (out / "robot.json5").write_text(robot_conf)
    (out / "operator.json5").write_text(op_conf)
    robot = launcher.start(f"robot-{name}", "robot_server.main", "--zenoh.zenoh-config", str(out / "robot.json5"),
                           "--zenoh.listen", listen, "--out", str(out), "--rerun", "off",
                           "--associator", str(out / "assoc.npz"), "--summary", str(out / "summary.json"))
    robot.wait_for("robot: listening", 60)
    op = launcher.start(f"operator-{name}", "operator_client.main", "--zenoh.zenoh-config",
                        str(out / "operator.json5"), "--zenoh.connect", connect, "--zenoh.listen",
                        "tcp/127.0.0.1:0", "--no-keyboard", "--duration-s", "4")
    op.popen.wait(60)
    time.sleep(0.3)
    robot.stop(60)
    return json.loads((out / "summary.json").read_text())


def test_user_password(launcher, tmp_path):
    creds = tmp_path / "credentials.txt"
    creds.write_text("operator:s3cret\nrobot:robotpw\n")
    robot_conf = json.dumps({"transport": {"auth": {"usrpwd": {"user": "robot", "password": "robotpw",
                                                               "dictionary_file": str(creds)}}}})

    def op(password: str) -> str:
        return json.dumps({"transport": {"auth": {"usrpwd": {"user": "operator", "password": password}}}})

    port = free_port()
    ok = _session(launcher, tmp_path, robot_conf, op("s3cret"), f"tcp/127.0.0.1:{port}",
                  f"tcp/127.0.0.1:{port}", "good")
    assert ok["accepted"] > 30 and ok["ticks"]["fresh"] > 30
    port = free_port()
    bad = _session(launcher, tmp_path, robot_conf, op("wrong"), f"tcp/127.0.0.1:{port}",
                   f"tcp/127.0.0.1:{port}", "bad")
    assert bad["received"] == 0 and bad["ticks"]["fresh"] == 0


def test_mutual_tls(launcher, tmp_path):
    trustme = pytest.importorskip("trustme")
    ca = trustme.CA()
    server = ca.issue_cert("localhost", "127.0.0.1")
    client = ca.issue_cert("operator.local")
    files = {}
    for name, blob in (("ca.pem", ca.cert_pem), ("server.key", server.private_key_pem),
                       ("server.pem", server.cert_chain_pems[0]), ("client.key", client.private_key_pem),
                       ("client.pem", client.cert_chain_pems[0])):
        blob.write_to_path(str(tmp_path / name))
        files[name] = str(tmp_path / name)
    robot_conf = json.dumps({"transport": {"link": {"tls": {
        "root_ca_certificate": files["ca.pem"], "listen_private_key": files["server.key"],
        "listen_certificate": files["server.pem"], "enable_mtls": True}}}})
    with_cert = json.dumps({"transport": {"link": {"tls": {
        "root_ca_certificate": files["ca.pem"], "connect_private_key": files["client.key"],
        "connect_certificate": files["client.pem"], "enable_mtls": True}}}})
    without_cert = json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": files["ca.pem"]}}}})
    port = free_port()
    ok = _session(launcher, tmp_path, robot_conf, with_cert, f"tls/localhost:{port}", f"tls/localhost:{port}",
                  "mtls-good")
    assert ok["accepted"] > 30 and ok["ticks"]["fresh"] > 30
    port = free_port()
    bad = _session(launcher, tmp_path, robot_conf, without_cert, f"tls/localhost:{port}", f"tls/localhost:{port}",
                   "mtls-bad")
    assert bad["received"] == 0 and bad["ticks"]["fresh"] == 0
