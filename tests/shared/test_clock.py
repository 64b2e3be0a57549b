import pytest

from shared.clock import ClockOffset, Exchange

MS = 1_000_000


def test_an_exchange_puts_the_answer_halfway_through_its_round_trip():
    e = Exchange(sent_ns=1000 * MS, remote_ns=6001 * MS, received_ns=1002 * MS)
    assert e.offset_ns == 5000 * MS and e.delay_ns == 2 * MS


def test_the_shortest_round_trip_of_the_kept_exchanges_sets_the_estimate():
    clock = ClockOffset(keep=3)
    assert clock.best is None and clock.applied_ns == 0 and clock.summary()["offset_ms"] is None
    # the remote runs 250 ms ahead; the replies' way back takes longer in the slow exchanges, which skews them
    for sent, back in ((0, 9), (100, 1), (200, 20)):
        assert clock.add(sent * MS, (sent + 1 + 250) * MS, (sent + 1 + back) * MS)
    assert clock.best.sent_ns == 100 * MS
    assert clock.applied_ns == 250 * MS
    assert clock.summary() == {"offset_ms": 250.0, "bound_ms": 1.0, "applied_ms": 250.0, "exchanges": 3}
    assert "250.0 ms ahead of this one (within 1.0 ms)" in clock.describe()
    for sent in (300, 400, 500):  # the good exchange leaves the window: the estimate follows the kept ones
        clock.add(sent * MS, (sent + 3 + 250) * MS, (sent + 6) * MS)
    assert clock.best.sent_ns == 300 * MS and clock.applied_ns == 250 * MS and clock.summary()["bound_ms"] == 3.0
    assert clock.exchanges == 6


def test_clocks_that_agree_within_the_bound_are_not_corrected():
    clock = ClockOffset()
    clock.add(0, 400_000, 1 * MS)  # 0.1 ms off the midpoint with a round trip of 1 ms: no proof they differ
    assert clock.best.offset_ns == pytest.approx(-100_000)
    assert clock.applied_ns == 0 and clock.summary()["applied_ms"] == 0.0
    assert clock.describe() == "the clocks agree within 0.5 ms"
    clock.add(10 * MS, 8 * MS, 10 * MS + 400_000)  # 2.2 ms behind within 0.2 ms: the better exchange, and a proof
    assert clock.applied_ns == -2_200_000 and "2.2 ms behind this one (within 0.2 ms)" in clock.describe()


def test_a_reply_before_its_query_is_not_taken():
    clock = ClockOffset()
    assert not clock.add(10 * MS, 5 * MS, 9 * MS)  # the local clock stepped back between the two
    assert clock.best is None and clock.exchanges == 0
