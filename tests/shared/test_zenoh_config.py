import json
import threading
import time

from experiments.launch import free_port
from shared.zenoh_config import ZenohArgs, build_config


def test_the_default_config_has_multicast_off_and_the_low_latency_transport_on():
    conf = build_config(ZenohArgs())
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/unicast/lowlatency")) is True
    assert json.loads(conf.get_json("transport/unicast/qos/enabled")) is False


def test_a_config_file_that_chooses_the_transport_keeps_its_choice(tmp_path):
    path = tmp_path / "site.json5"
    path.write_text("{ transport: { unicast: { qos: { enabled: true } } } }")
    conf = build_config(ZenohArgs(zenoh_config=path))
    assert json.loads(conf.get_json("transport/unicast/lowlatency")) is False
    assert json.loads(conf.get_json("transport/unicast/qos/enabled")) is True
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False  # still off: the file does not say


def test_a_peer_on_the_ordinary_transport_still_talks_to_the_project_s_processes(tmp_path):
    # a site's own Zenoh tools need not know the low-latency transport: the link falls back to the ordinary one
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ordinary = tmp_path / "ordinary.json5"
    ordinary.write_text("{ transport: { unicast: { lowlatency: false, qos: { enabled: true } } } }")
    got = threading.Event()
    ours = build_config(ZenohArgs(), default_listen=[endpoint], default_connect=[])
    theirs = build_config(ZenohArgs(zenoh_config=ordinary, connect=[endpoint]))
    with zenoh.open(ours) as listener, zenoh.open(theirs) as talker:
        sub = listener.declare_subscriber("plbm/test/interop", lambda sample: got.set())
        pub = talker.declare_publisher("plbm/test/interop")
        deadline = time.monotonic() + 10
        while not got.is_set() and time.monotonic() < deadline:
            pub.put(b"frame")
            got.wait(0.1)
        sub.undeclare()
        pub.undeclare()
    assert got.is_set()
