from operator_client.robot_watch import RobotWatch
from shared.wire import encode_state

RUN = 0xABC


def _state(last_seq, accepted, ticks, source="fresh", run=f"{RUN:016x}", overwritten=0):
    return encode_state({"tick": 1, "source": source, "ticks": ticks, "accepted": accepted, "run": run,
                         "last_seq": last_seq, "received": accepted, "rejected": {}, "overwritten": overwritten})


def test_the_status_line_says_what_share_of_the_frames_the_robot_took_and_what_it_did():
    w = RobotWatch(RUN)
    assert w.line(0.0) is None  # nothing heard yet
    w.on_bytes(_state(9, 10, {"fresh": 10, "last": 0}), 1.0)
    w.on_bytes(b"\xc1 junk", 1.1)
    w.on_bytes(encode_state({"tick": 1, "source": "fresh", "ticks": {"fresh": -1}, "accepted": 3}), 1.1)
    assert w.rejected == 2 and w.states == 1
    w.on_bytes(_state(159, 130, {"fresh": 100, "last": 50}), 5.0)  # 150 frames sent, 120 taken
    assert w.line(5.1) == ("the robot took 120 of the 150 frames sent since the last line (80%); its ticks fresh 64%, "
                           "last 36%; now fresh")
    w.on_bytes(_state(309, 280, {"fresh": 150, "last": 50, "recalled": 100}, source="recalled", overwritten=12), 10.0)
    assert w.line(10.1) == ("the robot took 150 of the 150 frames sent since the last line (100%), 12 of them too late "
                            "to be used; its ticks fresh 33%, recalled 67%; now recalled")
    assert w.summary() == {"states": 3, "rejected": 2, "frames_taken_frac": 0.9}
    assert w.line(14.0) == "no word from the robot for 4 s"


def test_the_line_says_when_the_robot_follows_another_run_and_an_older_robot_still_reads():
    w = RobotWatch(RUN)
    w.on_bytes(_state(5, 6, {"fresh": 6}, run=f"{0xDEF:016x}"), 1.0)
    assert w.line(1.5) == f"the robot follows another operator's run ({0xDEF:016x}), not this one ({RUN:016x})"
    old = RobotWatch(RUN)  # a robot from before `run` and `last_seq`: its ticks only
    old.on_bytes(encode_state({"tick": 1, "source": "fresh", "ticks": {"fresh": 5}, "accepted": 5}), 1.0)
    assert old.line(1.2) == "now fresh"
    old.on_bytes(encode_state({"tick": 2, "source": "last", "ticks": {"fresh": 8, "last": 2}, "accepted": 8}), 2.0)
    assert old.line(2.1) == "its ticks fresh 60%, last 40%; now last"
    assert old.summary() == {"states": 2, "rejected": 0}


def test_a_robot_that_restarts_counts_afresh():
    w = RobotWatch(RUN)
    w.on_bytes(_state(99, 100, {"fresh": 100}), 1.0)
    w.line(1.1)
    w.on_bytes(_state(149, 20, {"fresh": 20}), 3.0)  # restarted: its counters begin again
    assert w.line(3.1) == "now fresh"
    w.on_bytes(_state(179, 40, {"fresh": 40}), 4.0)
    assert w.line(4.1).startswith("the robot took 20 of the 30 frames")
    assert w.summary()["frames_taken_frac"] == round(20 / 30, 4)


def test_the_page_gets_the_line_clause_by_clause():
    w = RobotWatch(RUN)
    assert w.parts(0.0) is None
    w.on_bytes(_state(9, 10, {"fresh": 10}), 1.0)
    w.on_bytes(_state(39, 40, {"fresh": 20, "last": 10}, source="last", overwritten=2), 2.0)
    assert w.parts(2.1) == ["the robot took 30 of the 30 frames sent since the last line (100%), 2 of them too late to "
                            "be used", "its ticks fresh 50%, last 50%", "now last"]
    assert w.parts(9.0) == ["no word from the robot for 7 s"]
