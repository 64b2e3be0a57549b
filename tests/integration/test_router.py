"""Sessions through a Zenoh router: every process a client of `plbm-router`, nothing crosses sessions."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.scale import run_scale

pytestmark = pytest.mark.integration


def test_two_sessions_through_one_router_stay_apart(tmp_path):
    r = run_scale((1, 2), seconds=5.0, out=tmp_path)
    for row in r["results"]:
        assert row["frames_wrong_session"] == 0
        assert row["frames_accepted"] >= 0.8 * row["frames_sent"] > 0  # the router delivered nearly every frame
        assert row["transport_ms_p50"] < 5.0
        # pooled over the sessions' frames: never above the slowest session's own p99, equal to it with one session
        assert row["transport_ms_p99"] <= row["transport_ms_p99_worst_session"] + 0.002
        assert row["robot_cpu_pct_per_session"] > 0 and 0 < row["machine_cpu_pct"] <= 100
        assert row["run_queue_wait_ms_per_s"] >= 0
        assert 0 < row["operator_put_ms_p99"] < 50.0
        assert row["age_at_use_ms_p50"] > row["transport_ms_p50"]  # capture -> tick holds the transport and more
        assert row["age_at_use_ms_p99"] >= row["age_at_use_ms_p50"]
    assert r["checks"]["no_frame_crossed_sessions"]
    assert r["results"][0]["p99_over_one"] == 1.0 and r["sessions_within_2x"] in (1, 2)
    one = r["results"][0]
    assert abs(one["transport_ms_p99"] - one["transport_ms_p99_worst_session"]) <= 0.002


def test_the_probes_hear_every_sessions_frames_and_their_own_messages_through_the_router(tmp_path):
    """`--probes`: a passive listener ages every frame the operator published and the idle probe's messages; neither
    reaches a robot (no frame crosses sessions)."""
    r = run_scale((1,), seconds=5.0, out=tmp_path, probes=True)
    row = r["results"][0]
    assert row["frames_wrong_session"] == 0 and row["frames_accepted"] >= 0.8 * row["frames_sent"] > 0
    assert row["listener_frames"] >= 0.8 * row["frames_sent"]  # the operator's frames, heard beside the robot
    assert row["probe_messages"] >= 60  # 30 Hz for most of the 5 s
    for key in ("listener_ms_p50", "listener_ms_p99", "probe_ms_p50", "probe_ms_p99"):
        assert 0 < row[key] < 50.0, (key, row[key])


def test_the_raw_zenoh_baselines_of_the_transport_bench_measure_every_frame():
    """The bench's baselines: the ping-pong and the one-way stamp, each a short run between two real processes."""
    from experiments.transport import zenoh_oneway, zenoh_ping

    oneway = zenoh_oneway(n=40, interval_s=0.01)
    ping = zenoh_ping(n=40, interval_s=0.01, spin=False)
    assert len(oneway) == 40 and len(ping) >= 38
    for sample in (oneway, ping):
        assert np.all(sample > 0) and np.median(sample) < 20.0
