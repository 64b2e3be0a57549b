import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.wire import (
    MAX_FRAME_BYTES,
    SeqFilter,
    SkeletonFrame,
    StyleFrame,
    WireError,
    decode_clock,
    decode_state,
    encode_clock,
    encode_state,
    key_netem_style,
    key_operator_clock,
    key_operator_style,
    key_robot_state,
)

SIZES = {"z_g": 30, "z_f": 16}


def _frame(**kw):
    base = dict(session="default", run=42, seq=7, t_ns=123, z_g=np.arange(30) / 10, z_f=np.ones(16),
                pose=np.linspace(-1, 1, 18), decoupled=False)
    return StyleFrame(**{**base, **kw})


def test_round_trip():
    f = _frame()
    g = StyleFrame.decode(f.encode(), "default", SIZES)
    assert (g.session, g.run, g.seq, g.t_ns, g.decoupled) == ("default", 42, 7, 123, False)
    np.testing.assert_allclose(g.z_g, f.z_g, atol=1e-6)
    np.testing.assert_allclose(g.pose, f.pose, atol=1e-6)
    assert len(f.encode()) < 400


def test_stage_stamps_are_optional_and_old_frames_still_decode():
    g = StyleFrame.decode(_frame(stamps={"publish": 456, "encoded": 300}).encode(), "default", SIZES)
    assert g.stamps == {"publish": 456, "encoded": 300}
    assert StyleFrame.decode(_frame().encode(), "default", SIZES).stamps is None
    d = msgpack.unpackb(_frame().encode())
    d["gaze"] = [0.1, 0.2]  # a field this receiver does not know is ignored
    assert StyleFrame.decode(msgpack.packb(d), "default", SIZES).seq == 7


def test_the_head_is_optional_and_round_trips():
    g = StyleFrame.decode(_frame(head=(0.25, -0.1)).encode(), "default", SIZES)
    assert g.head == pytest.approx((0.25, -0.1), abs=1e-6)
    assert StyleFrame.decode(_frame().encode(), "default", SIZES).head is None
    old = msgpack.unpackb(_frame(head=(0.25, -0.1)).encode())  # what a receiver that predates it reads
    assert set(old) - {"v", "session", "run", "seq", "t_ns", "decoupled", "z_g", "z_f", "pose"} == {"head"}


def test_unseen_arms_are_said_only_when_true():
    assert StyleFrame.decode(_frame(arms_unseen=True).encode(), "default", SIZES).arms_unseen
    plain = _frame().encode()
    assert "arms_unseen" not in msgpack.unpackb(plain)  # the bytes of a frame with both arms seen are as before
    assert not StyleFrame.decode(plain, "default", SIZES).arms_unseen
    away = StyleFrame.decode(_frame(arms_unseen=True, arms_away=True).encode(), "default", SIZES)
    assert away.arms_away and away.arms_unseen
    assert "arms_away" not in msgpack.unpackb(plain) and not StyleFrame.decode(plain, "default", SIZES).arms_away


def test_decoupled_frames_carry_no_gesture():
    g = StyleFrame.decode(_frame(z_g=None, pose=None, decoupled=True).encode(), "default", SIZES)
    assert g.z_g is None and g.decoupled
    with pytest.raises(WireError, match="missing_field"):
        StyleFrame.decode(_frame(z_g=None).encode(), "default", SIZES)


def _mutate(**fields):
    d = msgpack.unpackb(_frame().encode())
    d.update(fields)
    return msgpack.packb({k: v for k, v in d.items() if v is not ...})


@pytest.mark.parametrize(("payload", "reason"), [
    (b"", "malformed"), (b"\xc1", "malformed"), (msgpack.packb([1, 2]), "malformed"),
    (b"\x00" * (MAX_FRAME_BYTES + 1), "too_large"),
    (_mutate(v=0), "version"), (_mutate(v=...), "version"),
    (_mutate(session="other"), "wrong_session"), (_mutate(session=3), "bad_type"),
    (_mutate(z_g=np.full(30, np.nan, "<f4").tobytes()), "non_finite"),
    (_mutate(z_g=np.full(30, np.inf, "<f4").tobytes()), "non_finite"),
    (_mutate(z_g=np.full(30, 1e30, "<f4").tobytes()), "out_of_range"),
    (_mutate(z_g=np.zeros(29, "<f4").tobytes()), "bad_size"),
    (_mutate(z_g=b"abc"), "bad_size"), (_mutate(z_g=[1.0] * 30), "bad_type"),
    (_mutate(seq=-1), "out_of_range"), (_mutate(seq="7"), "bad_type"), (_mutate(run=True), "bad_type"),
    (_mutate(decoupled="no"), "bad_type"), (_mutate(arms_unseen=1), "bad_type"),
    (_mutate(arms_away="yes"), "bad_type"),
    (_mutate(pose=np.zeros(17, "<f4").tobytes()), "bad_size"),
    (_mutate(stamps=[1, 2]), "bad_type"), (_mutate(stamps={"publish": -1}), "bad_type"),
    (_mutate(stamps={"publish": 1.5}), "bad_type"),
    (_mutate(head=[0.1, 0.2]), "bad_type"), (_mutate(head=np.zeros(3, "<f4").tobytes()), "bad_size"),
    (_mutate(head=np.array([4.0, 0.0], "<f4").tobytes()), "out_of_range"),
    (_mutate(head=np.array([np.nan, 0.0], "<f4").tobytes()), "non_finite"),
    (_mutate(stamps={str(k): k for k in range(9)}), "bad_type"),
])
def test_rejects_with_reason(payload, reason):
    with pytest.raises(WireError) as info:
        StyleFrame.decode(payload, "default", SIZES)
    assert info.value.reason == reason


@settings(max_examples=1500, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_random_bytes_only_raise_wire_error(data):
    try:
        StyleFrame.decode(data, "default", SIZES)
    except WireError:
        pass


@settings(max_examples=1500, deadline=None)
@given(st.data())
def test_fuzz_mutated_valid_frames_only_raise_wire_error(data):
    raw = bytearray(_frame().encode())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    try:
        f = StyleFrame.decode(bytes(raw), "default", SIZES)
    except WireError:
        return
    assert f.z_g is None or (len(f.z_g) == 30 and np.isfinite(f.z_g).all())


def test_seq_filter_order_duplicates_and_takeover():
    filt = SeqFilter(takeover_ns=100)
    assert filt.accept(_frame(run=1, seq=0), 0) is None
    assert filt.accept(_frame(run=1, seq=1), 10) is None
    assert filt.accept(_frame(run=1, seq=1), 11) == "duplicate"
    assert filt.accept(_frame(run=1, seq=0), 12) == "stale"
    assert filt.accept(_frame(run=2, seq=0), 50) == "other_run"  # run 1 is live: no takeover
    assert filt.accept(_frame(run=1, seq=5), 60) is None  # gaps are fine
    assert filt.accept(_frame(run=2, seq=0), 200) is None  # run 1 silent for 140 ns: run 2 takes over
    assert filt.accept(_frame(run=1, seq=6), 400) == "old_run"  # a replay of the ended run


def test_seq_wrap_at_uint64():
    filt = SeqFilter()
    top = 2**64 - 1
    assert filt.accept(_frame(seq=top - 1), 0) is None
    assert filt.accept(_frame(seq=top), 1) is None
    assert filt.accept(_frame(seq=0), 2) == "stale"  # no wrap within a run: a client restarts with a new run


def test_keys_and_state():
    assert key_operator_style() == "plbm/default/operator/style"
    assert key_netem_style("lab") == "plbm/lab/netem/style"
    assert key_robot_state() == "plbm/default/robot/state"
    with pytest.raises(WireError, match="bad_session"):
        key_operator_style("a/b")
    s = decode_state(encode_state({"tick": 3, "x": float("nan"), "v": np.float32(1.5), "l": [1.0, 2.0]}))
    assert s["tick"] == 3 and s["x"] is None and s["v"] == 1.5


def test_a_clock_reply_round_trips_and_anything_else_is_one_error():
    assert key_operator_clock("lab") == "plbm/lab/operator/clock"
    assert decode_clock(encode_clock(2**64 - 1, 1_700_000_000_123_456_789)) == (2**64 - 1, 1_700_000_000_123_456_789)
    cases = {b"\xc1": "malformed", msgpack.packb([1, 2]): "malformed", b"\x00" * 65: "too_large",
             msgpack.packb({"v": 2, "run": 1, "t_ns": 5}): "version",
             msgpack.packb({"v": 1, "run": 1}): "missing_field",
             msgpack.packb({"v": 1, "run": 1, "t_ns": -5}): "out_of_range",
             msgpack.packb({"v": 1, "run": "a", "t_ns": 5}): "bad_type"}
    for payload, reason in cases.items():
        with pytest.raises(WireError) as info:
            decode_clock(payload)
        assert info.value.reason == reason, payload


def test_skeleton_frame_round_trip_and_rejects():
    f = SkeletonFrame(5, np.random.default_rng(0).normal(size=(20, 3)))
    g = SkeletonFrame.decode(f.encode())
    np.testing.assert_allclose(g.joints, f.joints, atol=1e-6)
    with pytest.raises(WireError):
        SkeletonFrame.decode(b"junk")


def test_a_skeleton_frame_says_which_joints_its_tracker_tracks():
    joints = np.random.default_rng(1).normal(size=(20, 3))
    state = np.full(20, 2, np.uint8)
    state[5:8] = (0, 1, 0)
    joints[5] = np.nan  # an untracked joint's position is not used: NaN is allowed there
    g = SkeletonFrame.decode(SkeletonFrame(5, joints, state=state).encode())
    np.testing.assert_array_equal(g.state, state)
    assert g.seen.tolist() == [k not in (5, 7) for k in range(20)]
    assert SkeletonFrame.decode(SkeletonFrame(5, joints[[0, 1]]).encode()).seen.all()  # no state: all tracked
    for bad_state, reason in ((np.full(19, 2, np.uint8), "bad_size"), (np.full(20, 4, np.uint8), "out_of_range"),
                              (np.full(20, 2, np.uint8), "non_finite")):  # NaN where a joint is tracked
        with pytest.raises(WireError) as info:
            SkeletonFrame.decode(SkeletonFrame(5, joints, state=bad_state).encode())
        assert info.value.reason == reason
