"""The robot camera's audience: MediaPipe's Face Mesh on a camera or a video (the committed clip stands in for one)."""

import json
import time

import numpy as np
import pytest

from robot_server.audience import AUDIENCE_SOURCES, make_audience
from shared.errors import ConfigError
from tests.conftest import REPO

CLIP = REPO / "tests" / "data" / "video" / "singer_seated_640x360.mp4"


def test_a_video_of_the_audience_gives_the_largest_faces_features_and_none_once_nobody_is_seen():
    pytest.importorskip("mediapipe")
    audience = make_audience(f"video:{CLIP}", AUDIENCE_SOURCES, {})
    try:
        deadline = time.monotonic() + 30
        got = None
        while got is None and time.monotonic() < deadline:
            got = audience.read(0)
            time.sleep(0.05)
        assert got is not None and got.shape == (136,) and np.isfinite(got).all()
        time.sleep(2.0)
        stats = audience.stats()
        assert stats["images"] >= 30 and stats["face_frac"] > 0.9 and stats["error"] == ""
        assert stats["source"] == f"video {CLIP.name}"
    finally:
        audience.close()
    time.sleep(0.6)  # past `stale_s` with no image: the associator is told nobody is there
    assert audience.read(0) is None


def test_bad_audience_sources_say_why():
    with pytest.raises(ConfigError, match=r"camera 97 could not be opened .* pick one with --audience camera:INDEX"):
        make_audience("camera:97", AUDIENCE_SOURCES, {})
    with pytest.raises(ConfigError, match="--audience 'camera:front': camera:INDEX takes a number"):
        make_audience("camera:front", AUDIENCE_SOURCES, {})
    with pytest.raises(ConfigError, match="no such file"):
        make_audience("video:/nonexistent/audience.mp4", AUDIENCE_SOURCES, {})
    with pytest.raises(ConfigError, match="unknown audience source 'webcam'"):
        make_audience("webcam", AUDIENCE_SOURCES, {})


def test_the_robot_reports_its_audience_camera_in_the_summary(tmp_path):
    pytest.importorskip("mediapipe")
    from robot_server.main import main

    summary = tmp_path / "summary.json"
    assert main(["--audience", f"video:{CLIP}", "--duration-s", "4", "--rerun", "off", "--out", str(tmp_path),
                 "--associator", str(tmp_path / "assoc.npz"), "--summary", str(summary),
                 "--zenoh.listen", "tcp/127.0.0.1:0"]) == 0
    audience = json.loads(summary.read_text())["audience"]
    assert audience["images"] > 30 and audience["face_frac"] > 0.9 and audience["source_failures"] == 0


def test_a_wrong_audience_path_is_said_before_the_robot_loads_anything(tmp_path, capsys):
    from robot_server.main import main

    assert main(["--audience", "video:/nonexistent/audience.mp4", "--rerun", "off", "--out", str(tmp_path),
                 "--zenoh.listen", "tcp/127.0.0.1:0"]) != 0
    err = capsys.readouterr()
    assert "--audience 'video:/nonexistent/audience.mp4': no such file" in err.err + err.out
    assert "building the pipeline" not in err.err + err.out


def test_the_audiences_face_reaches_its_encoder_at_30_hz_whatever_the_tick_rate():
    from robot_server.audience import AudienceStyle
    from shared.models.bundle import Models

    encoder = Models.load().face_encoder
    faces = np.random.default_rng(4).normal(size=(61, 136))
    at_30 = AudienceStyle(encoder.stream(), 30.0)
    styles_30 = [at_30(k, faces[k]) for k in range(31)]
    at_60 = AudienceStyle(encoder.stream(), 60.0)  # the same faces seen twice as often: every other tick a new one
    styles_60 = [at_60(k, faces[k // 2]) for k in range(61)]
    assert all(np.allclose(styles_60[2 * k], styles_30[k]) for k in range(31))  # the same styles at the same times
    assert at_60(61, None) is None  # no face seen: no style
