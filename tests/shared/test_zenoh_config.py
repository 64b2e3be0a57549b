"""The Zenoh flags every process takes: endpoints are checked when the flags are parsed, before anything starts; the
account of who a session is connected to."""

import re
import socket

import pytest

from shared.errors import ConfigError
from shared.zenoh_config import Connections, SessionError, ZenohArgs, build_config, describe, open_session


@pytest.mark.parametrize("endpoint", ["tcp/127.0.0.1:7447", "tcp/[::1]:0", "tls/robot.site:7447", "udp/10.0.0.2:7447",
                                      "tcp/127.0.0.1:7447#iface=lo", "unixsock-stream//run/plbm/router.sock"])
def test_a_well_formed_endpoint_is_taken(endpoint):
    args = ZenohArgs(connect=[endpoint], listen=[endpoint])
    assert args.connect == [endpoint]


@pytest.mark.parametrize(("endpoint", "says"), [
    ("foo", "<protocol>/<address>"),
    ("tcp/", "<protocol>/<address>"),
    ("bogus/x", "unknown protocol 'bogus'"),
    ("tcp/127.0.0.1:notaport", "port 0-65535"),
    ("tcp/127.0.0.1:70000", "port 0-65535"),
    ("tcp/127.0.0.1", "port 0-65535"),
    ("tcp/:7447", "port 0-65535"),
])
def test_a_malformed_endpoint_is_refused_with_the_flag_that_gave_it(endpoint, says):
    with pytest.raises(ConfigError, match=re.escape("--zenoh.connect")) as err:
        ZenohArgs(connect=[endpoint])
    assert says in str(err.value)
    with pytest.raises(ConfigError, match=re.escape("--zenoh.listen")):
        ZenohArgs(listen=[endpoint])


def test_the_config_keeps_multicast_scouting_off_and_the_endpoints_given():
    conf = build_config(ZenohArgs(mode="client", connect=["tcp/127.0.0.1:7447"]))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'


def test_a_port_in_use_is_one_line_that_names_it_without_zenohs_source_locations():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(SessionError, match="in use") as err:
            open_session(build_config(ZenohArgs(listen=[f"tcp/127.0.0.1:{port}"])))
    text = str(err.value)
    assert str(port) in text and "--zenoh.listen" in text and ".rs:" not in text and "\n" not in text


def test_a_config_file_that_is_missing_or_no_json5_is_one_line_that_names_the_flag(tmp_path):
    bad = tmp_path / "site.json5"
    bad.write_text("{ not json")
    with pytest.raises(ConfigError) as err:
        build_config(ZenohArgs(zenoh_config=bad))
    said = str(err.value)
    assert said.startswith(f"--zenoh.zenoh-config {bad}: not a Zenoh config (JSON5)") and "\n" not in said
    assert ".rs:" not in said
    with pytest.raises(ConfigError, match=r"--zenoh\.zenoh-config .*: no such file"):
        build_config(ZenohArgs(zenoh_config=tmp_path / "missing.json5"))


def test_the_router_counts_who_is_connected_by_kind_with_the_peak_and_every_connection_seen():
    c = Connections()
    c.opened("a", "client")
    c.opened("b", "client")
    c.opened("r", "router")
    assert c.counts() == {"client": 2, "peer": 0, "router": 1}
    assert c.closed("a") == "client" and c.closed("a") is None  # a second close of the same node: nothing to forget
    c.opened("a", "client")  # it came back
    c.closed("b")
    assert c.counts() == {"client": 1, "peer": 0, "router": 1}
    assert c.seen == {"client": 3, "peer": 0, "router": 1} and c.peak == {"client": 2, "peer": 0, "router": 1}
    assert describe(c.counts()) == "1 client, 0 peers, 1 router"


@pytest.mark.parametrize(("flags", "message"), [
    (["--status-every-s", "0"], "--status-every-s must be positive"),
    (["--duration-s", "-1"], "--duration-s must be positive"),
    (["--zenoh.mode", "client"], "--zenoh.mode client: plbm-router is the router the clients connect to"),
])
def test_bad_router_flags_are_one_clear_line_and_exit_2(flags, message, capsys):
    from router.main import main

    assert main(flags) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"plbm-router: error: {message}"), last
