"""`plbm-lab linkloss` in small: the operator behind a virtual link that drops packets (needs root, ip and nft;
skipped where they are missing)."""

import subprocess

import pytest

from experiments.linkloss import missing_tools, run_linkloss

pytestmark = [pytest.mark.integration,
              pytest.mark.skipif(missing_tools() is not None, reason=f"plbm-lab linkloss: {missing_tools()}")]


def test_tcp_turns_lost_packets_into_late_frames_and_the_link_is_removed_after(tmp_path):
    result = run_linkloss((0, 10), 6.0, tmp_path)
    clean, lossy = result["results"]
    assert clean["frames_accepted"] == clean["frames_sent"] > 100 and clean["latency_ms"]["p99"] < 20.0, clean
    # 10% of the packets lost each way: TCP retransmits, so no frame is lost and some come a retransmission late
    assert lossy["frames_accepted"] == lossy["frames_sent"] > 100 and lossy["latency_ms"]["max"] > 25.0, lossy
    assert lossy["executed_collision_points"] == 0
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True).stdout
    tables = subprocess.run(["nft", "list", "tables"], capture_output=True, text=True, check=True).stdout
    assert "plbm-loss-" not in names and "plbm_linkloss" not in tables
