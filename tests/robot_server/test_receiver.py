import itertools
import time
from types import SimpleNamespace

import numpy as np
import pytest

from robot_server.loop import MAX_SEGMENTS, TickLog
from robot_server.receiver import CLOCK_SETTLE, CLOCK_WAIT_S, ClockProbe, Receiver
from shared.loss import Bernoulli, NoLoss
from shared.wire import StyleFrame, encode_clock

SIZES = {"z_g": 30, "z_f": 16}


def _frame(seq, run=1, **kw):
    return StyleFrame("default", run, seq, 1, kw.get("z_g", np.zeros(30)), np.zeros(16)).encode()


def test_rejected_frames_leave_the_state_untouched():
    r = Receiver("default", SIZES, NoLoss())
    r.on_bytes(_frame(5))
    taken = r.take()
    assert taken is not None and taken.frame.seq == 5
    before = (r.filter.run, r.filter.last_seq, r.accepted)
    for junk in (b"\xff", _frame(6, z_g=np.full(30, np.nan)), _frame(4), _frame(5), b"\x00" * 9000):
        r.on_bytes(junk)
    assert r.take() is None
    assert (r.filter.run, r.filter.last_seq, r.accepted) == before
    assert r.rejected == {"malformed": 1, "non_finite": 1, "stale": 1, "duplicate": 1, "too_large": 1}
    r.on_bytes(_frame(7))
    assert r.take().frame.seq == 7


def test_newest_frame_wins_and_the_shim_drops_by_seed():
    r = Receiver("default", SIZES, NoLoss())
    for k in range(3):
        r.on_bytes(_frame(k))
    assert r.take().frame.seq == 2 and r.overwritten == 2
    shim = Receiver("default", SIZES, Bernoulli(0.5, seed=3))
    for k in range(400):
        shim.on_bytes(_frame(k))
    model = Bernoulli(0.5, seed=3)
    assert shim.shim_dropped == sum(model.dropped(1, k) for k in range(400))


def test_a_taken_frame_says_how_many_of_its_runs_frames_never_arrived_since_the_last_one_taken():
    r = Receiver("default", SIZES, NoLoss())
    r.on_bytes(_frame(1))
    assert r.take().lost is None  # the run's first frame: nothing known before it
    r.on_bytes(_frame(2))
    assert r.take().lost == 0
    r.on_bytes(_frame(4))  # 3 never came
    assert r.take().lost == 1
    r.on_bytes(_frame(5))
    r.on_bytes(_frame(6))  # 5 arrived, late, and was overwritten: not lost
    assert r.take().lost == 0
    r.on_bytes(_frame(6))  # a duplicate changes nothing
    r.on_bytes(_frame(9))
    assert r.take().lost == 2
    shim = Receiver("default", SIZES, Bernoulli(0.5, seed=3))
    taken = []
    for k in range(40):
        shim.on_bytes(_frame(k))
        got = shim.take()
        if got is not None:
            taken.append((got.frame.seq, got.lost))
    assert all(lost == seq - prev - 1 for (prev, _), (seq, lost) in itertools.pairwise(taken))  # the shim's drops
    assert sum(lost for _, lost in taken[1:]) == shim.shim_dropped - taken[0][0]


def test_a_closed_receiver_takes_and_counts_nothing_more():
    r = Receiver("default", SIZES, NoLoss())
    r.on_bytes(_frame(1))
    r.close()  # the session's figures are final: Zenoh may still deliver until its teardown
    for payload in (_frame(2), b"\xff"):
        r.on_bytes(payload)
    assert (r.received, r.accepted, r.rejected) == (1, 1, {})
    assert r.take().frame.seq == 1 and r.take() is None


def test_source_segments_are_run_length_and_bounded():
    log = TickLog()
    for k, s in enumerate(["rest", "rest", "fresh", "last", "last"]):
        log.add_source(k, s)
    assert log.segments == [["rest", 0, 2], ["fresh", 2, 1], ["last", 3, 2]]
    for k in range(2 * MAX_SEGMENTS):
        log.add_source(10 + k, "fresh" if k % 2 else "last")
    assert len(log.segments) == MAX_SEGMENTS


def _locked_grid(arrival_hz: float, offset_s: float, jitter_s: float, tick_hz: float = 30.0, ticks: int = 300,
                 from_tick: int | None = None) -> tuple[object, list[float]]:
    """Simulate a loop ticking at `tick_hz` whose phase lock sees frames arrive at `arrival_hz`; returns the lock and
    each frame's wait from arrival to the next tick [s] from `from_tick` on (default: over the last third)."""
    from robot_server.arrivals import PhaseLock
    from robot_server.receiver import ARRIVALS
    from shared.process import RateTimer

    clock = [0.0]
    timer = RateTimer(tick_hz, clock=lambda: clock[0])
    lock = PhaseLock(timer.period_s)
    rng = np.random.default_rng(3)
    arrivals = offset_s + np.arange(int(ticks / tick_hz * arrival_hz) + 5) / arrival_hz
    arrivals = arrivals + rng.normal(0, jitter_s, len(arrivals))
    waits: list[float] = []
    for k in range(ticks):
        deadline = timer.deadline
        seen = arrivals[arrivals <= deadline]
        if k > (2 * ticks // 3 if from_tick is None else from_tick):
            waits += [deadline - a for a in seen if deadline - timer.period_s < a <= deadline]
        timer.shift(lock.correction_s(seen[-ARRIVALS:], deadline))  # what the receiver keeps
        clock[0] = timer.start + (timer.ticks + 1) * timer.period_s  # sleep exactly to the next deadline
        timer.wait()
    return lock, waits


def test_phase_lock_puts_the_tick_just_after_the_frames():
    # frames at the tick's rate, arriving 12 ms into the period with 2 ms of jitter: the tick moves to just after
    # nearly all of them
    lock, waits = _locked_grid(30.0, 0.012, 0.002)
    assert lock.locked
    w = np.array(waits)
    assert len(w) > 80
    assert np.percentile(w, 50) < 0.008  # from up to a whole period (33 ms) to a few milliseconds
    assert np.mean(w > 0.020) < 0.02  # and almost no frame misses its tick


def test_phase_lock_is_found_within_an_operators_first_frames():
    """Frames that arrive 5 ms after the free-running tick (each would wait 28 ms): the lock moves the whole way on
    the tick that finds it, so from the tenth frame on none waits more than half a period."""
    lock, waits = _locked_grid(30.0, 0.005, 0.0005, ticks=90, from_tick=10)
    assert lock.locked
    assert max(waits) < 0.5 / 30.0 and np.median(waits) < 0.004


def test_phase_lock_leaves_a_mismatched_rate_alone():
    # a 25 fps camera against a 30 Hz tick: its frames land on every phase, there is nothing to lock to
    from robot_server.arrivals import PhaseLock

    lock, _ = _locked_grid(25.0, 0.0, 0.001)
    assert not lock.locked
    assert PhaseLock(1 / 30).correction_s(np.arange(5) / 30, 0.0) == 0.0  # too few frames to say


def test_the_frame_rate_is_read_from_the_frames_and_an_unlockable_one_is_named():
    # a 25 fps operator through 50% loss: its rate from the frames' own sequence numbers and stamps, and a 30 Hz
    # tick cannot lock onto it; 15 fps (every second tick) and 30 fps can be locked onto; a new run starts afresh
    from robot_server.arrivals import FrameRate

    rng = np.random.default_rng(0)

    def fed(fps: float, seconds: float, run: int = 1, lost: float = 0.0) -> FrameRate:
        rate = FrameRate(30.0)
        for seq in range(int(fps * seconds)):
            if seq == 0 or rng.random() >= lost:
                rate.add(run, seq, int(1e9 * (100.0 + seq / fps + rng.normal(0, 0.002))))
        return rate

    r25 = fed(25.0, 6.0, lost=0.5)
    assert r25.hz is not None and abs(r25.hz - 25.0) < 0.1
    assert r25.unlockable()
    assert fed(25.0, 2.0).hz is None and not fed(25.0, 2.0).unlockable()  # too short to say
    assert not fed(15.0, 6.0, lost=0.3).unlockable()
    assert not fed(30.0, 6.0).unlockable()
    assert not fed(29.5, 6.0).unlockable()  # within the lock's tolerance
    r = fed(25.0, 6.0)
    r.add(2, 0, int(200e9))  # another operator run: its rate is not known yet
    assert r.run == 2 and r.hz is None


def test_the_link_says_when_the_operators_frames_start_and_when_another_run_takes_over():
    r = Receiver("default", SIZES, NoLoss())
    r.on_bytes(b"\xff")  # a reject is counted, not told
    assert r.take_events() == []
    r.on_bytes(_frame(1, run=0xA))
    r.on_bytes(_frame(2, run=0xA))
    assert r.take_events() == [f"the operator's frames are arriving (run {0xA:016x})"]
    assert r.take_events() == []  # taken once
    r.filter.takeover_ns = 0  # the run counts as silent at once: a restarted operator takes over
    r.on_bytes(_frame(1, run=0xB))
    assert r.take_events() == [f"run {0xB:016x} took over from {0xA:016x}"]


def test_figures_across_the_two_clocks_are_corrected_by_what_the_clock_replies_show():
    ahead_ns = 5_000_000_000  # the operator's machine runs 5 s ahead of the robot's

    def frame(run, seq, age_ns, clock_ns):  # captured `age_ns` ago on a clock `clock_ns` ahead, published 1 ms later
        captured = time.time_ns() + clock_ns - age_ns
        return StyleFrame("default", run, seq, captured, np.zeros(30), np.zeros(16),
                          stamps={"publish": captured + 1_000_000}).encode()

    r = Receiver("default", SIZES, NoLoss())
    assert not r.clock_wanted() and r.clock_summary() is None  # no run followed: no frame waits for a clock
    r.on_bytes(frame(0xA, 1, 2_000_000, ahead_ns))  # before its run's first reply: its figures wait
    got = r.take()
    assert got.clock_ns is None and got.age_ms(time.time_ns()) is None
    assert len(r.latency_ms) == 0 and r.awaiting_clock == 1 and r.clock_wanted()
    r.take_events()
    t = time.time_ns()
    r.on_clock(t, b"\xff", t + 1)
    assert r.clock_rejected == 1 and r.clock_wanted()
    r.on_clock(t, encode_clock(0xA, t + 300_000 + ahead_ns), t + 600_000)
    assert r.clock_summary()["applied_ms"] == pytest.approx(5000.0)
    assert r.clock_wanted()  # one exchange: asked quickly until CLOCK_SETTLE are in
    for k in range(1, CLOCK_SETTLE):
        r.on_clock(t + k, encode_clock(0xA, t + k + 300_000 + ahead_ns), t + k + 600_000)
    assert not r.clock_wanted()
    assert r.take_events() == [f"the operator's run {0xA:016x}: its clock is 5000.0 ms ahead of this one (within "
                               "0.3 ms); its frames' latency and age are corrected for it"]
    r.on_bytes(frame(0xA, 2, 2_000_000, ahead_ns))
    got = r.take()
    assert got.clock_ns == ahead_ns and 2.0 <= got.age_ms(time.time_ns()) < 100.0
    assert 2.0 <= r.latency_ms.values()[0] < 100.0 and 1.0 <= r.stage_ms["transport"].values()[0] < 100.0
    # another operator, on a machine whose clock agrees with the robot's, takes over: its own clock counts
    t = time.time_ns()
    r.on_clock(t, encode_clock(0xB, t + 250_000), t + 600_000)
    assert r.take_events() == []  # not the run followed yet
    r.filter.takeover_ns = 0
    r.on_bytes(frame(0xB, 1, 1_000_000, 0))
    assert r.take_events() == [f"run {0xB:016x} took over from {0xA:016x}; the clocks agree within 0.3 ms"]
    assert r.take().clock_ns == 0 and 1.0 <= r.latency_ms.values()[1] < 100.0
    assert r.clock_summary() == {"offset_ms": -0.05, "bound_ms": 0.3, "applied_ms": 0.0, "exchanges": 1}


def test_a_run_that_never_answers_the_clock_counts_uncorrected_after_a_while():
    r = Receiver("default", SIZES, NoLoss())
    now_s = time.monotonic()
    for k, after_s in enumerate((0.0, 0.5, CLOCK_WAIT_S + 0.01)):
        r.on_bytes(StyleFrame("default", 0xC, k, time.time_ns() - 1_000_000, np.zeros(30), np.zeros(16)).encode(),
                   time.time_ns(), now_s + after_s)
    assert r.awaiting_clock == 2 and len(r.latency_ms) == 1 and 1.0 <= r.latency_ms.values()[0] < 100.0
    assert r.take().clock_ns == 0 and r.clock_wanted() and r.clock_summary() is None


def test_the_clock_probe_asks_at_once_for_a_new_run_and_often_until_it_answers_then_seldom():
    r = Receiver("default", SIZES, NoLoss())
    asked, answering = [], []

    def query(on_reply):  # an operator 2 ms ahead, once it answers; the second query fails
        asked.append(time.monotonic())
        if len(asked) == 2:
            raise RuntimeError("the session is closing")
        if answering:
            answer = encode_clock(0xD, time.time_ns() + 2_000_000)
            on_reply(SimpleNamespace(ok=SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: answer))))

    probe = ClockProbe(r, query, every_s=0.5, wanted_every_s=0.02).start()
    try:
        time.sleep(0.2)  # no run followed: the first query, then one every 0.5 s
        assert len(asked) == 1
        r.on_bytes(StyleFrame("default", 0xD, 1, time.time_ns(), np.zeros(30), np.zeros(16)).encode())
        time.sleep(0.2)  # a new run: asked at once, then every 0.02 s while its frames wait for its clock
        assert len(asked) >= 4 and probe.failed == 1 and r.clock_wanted()
        answering.append(True)
        deadline = time.monotonic() + 2.0
        while r.clock_wanted() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not r.clock_wanted() and r.clock_summary()["applied_ms"] == pytest.approx(2.0, abs=1.0)
        n = len(asked)
        time.sleep(0.3)  # its clock is known: every 0.5 s
        assert len(asked) - n <= 1
    finally:
        probe.close()
    assert not probe._thread.is_alive()


def test_a_run_that_never_answers_is_asked_for_its_clock_only_while_its_frames_wait():
    r = Receiver("default", SIZES, NoLoss())
    r.on_bytes(StyleFrame("default", 0xE, 1, time.time_ns(), np.zeros(30), np.zeros(16)).encode(), None,
               time.monotonic() - CLOCK_WAIT_S - 0.1)  # its first frame came longer ago than the wait
    assert not r.clock_wanted()
