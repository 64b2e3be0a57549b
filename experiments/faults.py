"""`plbm-lab faults`: a fault campaign against the real processes on loopback. Each case states what it expects,
observes it, and passes or fails."""

from __future__ import annotations

import json
import os
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from experiments.launch import Launcher, free_port, launched
from shared.associator import Associator
from shared.wire import StyleFrame, decode_state, key_operator_clock, key_operator_style, key_robot_state
from shared.zenoh_config import EPHEMERAL_LOOPBACK, ZenohArgs, build_config

MAX_JOINT_SPEED = 4.0  # rad/s, the robot's default limit


@dataclass
class Case:
    """One row of the campaign's table."""

    case: str
    expected: str
    observed: str
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON row."""
        return dict(self.__dict__)


class Watch:
    """The robot's published states, with arrival times."""

    def __init__(self, endpoint: str) -> None:
        import zenoh

        conf = build_config(ZenohArgs(), default_listen=[EPHEMERAL_LOOPBACK], default_connect=[endpoint])
        self.session = zenoh.open(conf)
        self.states: list[tuple[float, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(key_robot_state(), self._on)

    def _on(self, sample: Any) -> None:
        with self._lock:
            self.states.append((time.monotonic(), decode_state(sample.payload.to_bytes())))

    def since(self, t: float) -> list[tuple[float, dict[str, Any]]]:
        """States after t."""
        with self._lock:
            return [(x, s) for x, s in self.states if x > t]

    def first(self, pred: Callable[[float, dict[str, Any]], bool], timeout_s: float) -> float | None:
        """The arrival time of the first state that satisfies pred, waiting up to timeout_s."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for x, s in self.states:
                    if pred(x, s):
                        return x
            time.sleep(0.05)
        return None

    def close(self) -> None:
        """Close the session."""
        self._sub.undeclare()
        self.session.close()


def _robot(launcher: Launcher, endpoint: str, out: Path, name: str = "robot", *extra: str) -> Any:
    proc = launcher.start(name, "robot_server.main", "--zenoh.listen", endpoint, "--out", str(out), "--rerun", "off",
                          "--associator", str(out / "assoc.npz"), "--summary", str(out / f"{name}.json"),
                          "--associator-save-every-s", "1", "--brain.hold-s", "1.0", "--brain.rest-s", "3.0",
                          *extra)
    proc.wait_for("robot: listening", 60)
    return proc


def _operator(launcher: Launcher, endpoint: str, name: str = "operator", *extra: str) -> Any:
    proc = launcher.start(name, "operator_client.main", "--zenoh.connect", endpoint, "--no-keyboard", *extra)
    proc.wait_for("publishing", 60)
    return proc


def case_operator_kill(out: Path, seconds: float) -> list[Case]:
    """kill -9 the operator mid-gesture: last -> recalled -> rest within joint speed limits; a restart resumes."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with launched(out) as launcher:
        robot = _robot(launcher, endpoint, out)
        watch = Watch(endpoint)
        try:
            op = _operator(launcher, endpoint)
            time.sleep(seconds)
            os.kill(op.popen.pid, signal.SIGKILL)
            killed = time.monotonic()
            op.popen.wait(5)
            time.sleep(4.5)
            order: list[str] = []
            for _, s in watch.since(killed + 0.25):
                if not order or order[-1] != s["source"]:
                    order.append(s["source"])
            op2 = _operator(launcher, endpoint, "operator2")
            started = time.monotonic()
            resumed = watch.first(lambda t, s: t > started and s["source"] == "fresh", 5.0)
            op2.stop()
        finally:
            watch.close()
        robot.stop(60)
    s = json.loads((out / "robot.json").read_text())
    resume_s = None if resumed is None else resumed - started
    return [
        Case("operator kill -9", "sources last -> recalled -> rest", " -> ".join(order[:3]),
             order[:3] == ["last", "recalled", "rest"]),
        Case("operator kill -9: smooth", f"joint speed <= {MAX_JOINT_SPEED} rad/s, no limit violation",
             f"max {s['max_joint_speed_rad_s']:.2f} rad/s, {s['joint_limit_violations']} violations",
             s["max_joint_speed_rad_s"] <= MAX_JOINT_SPEED + 1e-6 and s["joint_limit_violations"] == 0),
        Case("operator restart", "fresh frames again within 1 s of its first publish",
             "never" if resume_s is None else f"{resume_s:.2f} s", resume_s is not None and resume_s < 1.0),
    ]


def case_robot_kill(out: Path, seconds: float) -> list[Case]:
    """kill -9 the robot (also while it saves), restart it: the associator comes back from its checkpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with launched(out) as launcher:
        robot = _robot(launcher, endpoint, out)
        op = _operator(launcher, endpoint)
        time.sleep(seconds)
        for _ in range(3):  # kill it at random points of its save cycle, restart, kill again
            os.kill(robot.popen.pid, signal.SIGKILL)
            robot.popen.wait(5)
            loadable = Associator.load(out / "assoc.npz").n
            robot = _robot(launcher, endpoint, out, "robot")
            time.sleep(1.0 + np.random.default_rng(len(launcher.procs)).uniform(0, 1))
        text = robot.text()
        restored = "restored associator" in text
        op.stop()
        robot.stop(60)
    nodes = Associator.load(out / "assoc.npz").n
    return [
        Case("robot kill -9 + restart", "associator restored from its checkpoint, never corrupt",
             f"restored: {restored}; checkpoint loads with {loadable} nodes, {nodes} at the end",
             restored and loadable > 0 and nodes >= loadable),
    ]


def case_loss(out: Path, seconds: float, loss: float, burst: float | None) -> list[Case]:
    """Heavy loss through netem: no boundary or joint-limit violation; smoother than the reactive clamp."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    name = f"netem loss {loss:g}" + (f", bursts of {burst:g}" if burst else "")
    with launched(out) as launcher:
        robot = _robot(launcher, endpoint, out, "robot", "--via-netem")
        args = ["--loss-rate", str(loss), "--seed", "5", "--zenoh.connect", endpoint]
        if burst:
            args += ["--burst-len", str(burst)]
        netem = launcher.start("netem", "netem.main", *args)
        netem.wait_for("netem:", 30)
        time.sleep(0.5)
        op = _operator(launcher, endpoint, "operator", "--duration-s", str(seconds))
        op.popen.wait(seconds + 30)
        netem.stop()
        robot.stop(60)
    s = json.loads((out / "robot.json").read_text())
    contacts = {k: s[f"contacts_{k}"] for k in ("table", "audience", "self")}
    return [Case(name, "0 collision points commanded and executed, 0 contacts, 0 joint-limit violations, jerk <= "
                       "reactive clamp's",
                 f"{s['collision_points']} points, {s['executed_collision_points']} executed, contacts {contacts}, "
                 f"{s['joint_limit_violations']} violations, jerk {s['jerk']:.3f} vs reactive "
                 f"{s['jerk_reactive_shadow']:.3f}",
                 s["collision_points"] == 0 and s["executed_collision_points"] == 0 and not any(contacts.values())
                 and s["joint_limit_violations"] == 0 and s["jerk"] <= s["jerk_reactive_shadow"])]


def case_hostile(out: Path) -> list[Case]:
    """Hostile bytes and values: each counted and ignored, the robot keeps running and still obeys good frames."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    good = StyleFrame("default", 9, 0, time.time_ns(), np.zeros(30), np.zeros(16))
    d = msgpack.unpackb(good.encode())
    hostile = {
        "malformed": b"\xc1\xff garbage", "too_large": b"\x00" * 100_000, "version": msgpack.packb({**d, "v": 99}),
        "non_finite": msgpack.packb({**d, "z_g": np.full(30, np.inf, "<f4").tobytes()}),
        "out_of_range": msgpack.packb({**d, "z_g": np.full(30, 1e9, "<f4").tobytes()}),
        "bad_size": msgpack.packb({**d, "z_g": np.zeros(300, "<f4").tobytes()}),
        "wrong_session": msgpack.packb({**d, "session": "intruder"}),
    }
    with launched(out) as launcher:
        robot = _robot(launcher, endpoint, out)
        conf = build_config(ZenohArgs(), default_listen=[EPHEMERAL_LOOPBACK], default_connect=[endpoint])
        with zenoh.open(conf) as session:
            # an operator's clock that answers garbage: counted, and the frames' figures do not take it
            clock = session.declare_queryable(key_operator_clock(), lambda q: q.reply(q.key_expr, b"\xc1 not a clock"))
            pub = session.declare_publisher(key_operator_style())
            deadline = time.monotonic() + 10
            while not pub.matching_status.matching and time.monotonic() < deadline:  # type: ignore[attr-defined]
                time.sleep(0.05)
            for payload in hostile.values():
                pub.put(payload)
                time.sleep(0.02)
            rng = np.random.default_rng(0)
            for _ in range(200):  # random mutations of a valid frame
                raw = bytearray(good.encode())
                for _ in range(4):
                    raw[rng.integers(len(raw))] = rng.integers(256)
                pub.put(bytes(raw))
            for seq in range(1, 30):
                pub.put(StyleFrame("default", 9, seq, time.time_ns(), np.zeros(30), np.zeros(16)).encode())
                time.sleep(0.02)
            time.sleep(0.5)
            alive = robot.popen.poll() is None
            pub.undeclare()
            clock.undeclare()
        robot.stop(60)
    s = json.loads((out / "robot.json").read_text())
    counted = all(s["rejected"].get(k, 0) >= 1 for k in hostile) and s["clock_replies_rejected"] >= 1
    return [Case("hostile frames", "each kind counted and ignored, bad clock replies too; robot alive; good frames "
                 "still used", f"rejected {s['rejected']}, clock replies {s['clock_replies_rejected']}; alive "
                 f"{alive}; fresh ticks {s['ticks']['fresh']}", counted and alive and s["ticks"]["fresh"] > 0)]


def run_faults(short: bool = False, out: Path | None = None) -> list[Case]:
    """The whole campaign (about 90 s; `short` about 60 s)."""
    out = out or Path(tempfile.mkdtemp(prefix="plbm-faults-"))
    seconds = 3.0 if short else 8.0
    cases: list[Case] = []
    for name, fn in (("operator", lambda o: case_operator_kill(o, seconds)),
                     ("robot", lambda o: case_robot_kill(o, seconds)),
                     ("loss90", lambda o: case_loss(o, seconds + 3, 0.9, None)),
                     ("bursts", lambda o: case_loss(o, seconds + 3, 0.5, 30.0)),
                     ("hostile", case_hostile)):
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        cases += fn(folder)
    return cases
