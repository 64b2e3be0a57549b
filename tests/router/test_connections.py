"""`plbm-router`'s account of who is connected (router/main.py): counts by kind, the peak, and what it has seen."""

from __future__ import annotations

from router.main import Connections, describe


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
