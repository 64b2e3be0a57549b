import numpy as np

from robot_server.loop import MAX_SEGMENTS, TickLog
from robot_server.receiver import Receiver
from shared.loss import Bernoulli, NoLoss
from shared.wire import StyleFrame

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


def test_source_segments_are_run_length_and_bounded():
    log = TickLog()
    for k, s in enumerate(["rest", "rest", "fresh", "last", "last"]):
        log.add_source(k, s)
    assert log.segments == [["rest", 0, 2], ["fresh", 2, 1], ["last", 3, 2]]
    for k in range(2 * MAX_SEGMENTS):
        log.add_source(10 + k, "fresh" if k % 2 else "last")
    assert len(log.segments) == MAX_SEGMENTS


def test_phase_error_wraps_to_the_nearer_tick():
    from robot_server.loop import phase_error_s

    period = 1 / 30
    assert abs(phase_error_s(0.010, 0.002, period) - 0.008) < 1e-12  # tick 8 ms too late: move earlier
    assert abs(phase_error_s(0.030, 0.002, period) - (0.028 - period)) < 1e-12  # nearly a period: move later
    assert abs(phase_error_s(0.002, 0.002, period)) < 1e-12
