"""The Kinect v2 (KinectReader CSV) loader on the two real captures and on malformed files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shared.data.cli import main as data_main
from shared.data.load import load_clips
from shared.data.msrc import KINECT2, load_kinect2, sniff_format
from shared.errors import DataError
from shared.features import limb_lengths

KINECT = Path(__file__).resolve().parents[2] / "data" / "kinect"


@pytest.mark.parametrize("name, seconds", [("wavehand", 5.2), ("drawlines", 7.2)])
def test_real_captures_load_as_an_adult_at_30_hz(name, seconds):
    clip = load_kinect2(KINECT / f"{name}.csv")
    assert clip.format == "kinect2" and clip.fps == 30.0
    assert abs(clip.duration_s - seconds) < 0.2
    arms = limb_lengths(clip.joints)[[0, 1, 3, 4]]  # upper arms and forearms [m]
    assert ((arms > 0.18) & (arms < 0.32)).all(), arms
    assert np.isfinite(clip.features()).all()
    assert clip.meta["tracked_frac"] == 1.0


def test_the_format_is_told_by_the_width_and_load_clips_dispatches():
    assert sniff_format(KINECT / "wavehand.csv") is KINECT2
    assert [c.format for c in load_clips([KINECT])] == ["kinect2", "kinect2"]


def test_inspect_reports_kinect2(capsys):
    assert data_main(["inspect", str(KINECT / "wavehand.csv"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "kinect2" and report["frames"] > 150


def _lines(n: int = 40, untracked: tuple[int, int] | None = None, step_ticks: int = 333_333) -> str:
    real = (KINECT / "wavehand.csv").read_text().splitlines()[:n]
    out = []
    for k, line in enumerate(real):
        vals = line.rstrip(",").split(",")
        vals[0] = str(1_000_000 + k * step_ticks)
        if untracked is not None and k == untracked[0]:
            vals[1 + 4 * untracked[1] + 3] = "0"
            vals[1 + 4 * untracked[1]] = "99"  # garbage where the sensor lost the joint
        out.append(",".join(vals) + ",")
    return "\n".join(out) + "\n"


def test_untracked_joints_are_interpolated_and_dropped_frames_bridged(tmp_path):
    path = tmp_path / "k.csv"
    text = _lines(untracked=(10, 10)).splitlines()  # WristRight lost in frame 10
    del text[20]  # a dropped frame: a 67 ms step in the timestamps
    path.write_text("\n".join(text) + "\n")
    clip = load_kinect2(path)
    assert np.abs(clip.joints).max() < 5.0  # the garbage never reaches the skeleton
    assert abs(clip.duration_s - 40 / 30) < 0.1


def test_malformed_files_name_the_line(tmp_path):
    bad = tmp_path / "short.csv"
    bad.write_text(_lines(3) + "1,2,3,\n" + _lines(40).splitlines()[5] + "\n")
    with pytest.raises(DataError, match=r"short.csv:4: row has 3 values, expected 101"):
        load_kinect2(bad)
    odd = tmp_path / "odd.csv"
    odd.write_text("1,2,3,4,5\n")
    with pytest.raises(DataError, match=r"odd.csv:1: row has 5 values; a skeleton CSV has msrc12 \(81\), kinect2"):
        sniff_format(odd)
    back = tmp_path / "back.csv"
    lines = _lines(5).splitlines()
    lines[3] = "5" + lines[3][lines[3].index(","):]
    back.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"back.csv:4: timestamps do not increase"):
        load_kinect2(back)


def test_a_capture_cut_off_while_writing_its_last_line_loads_without_that_line(tmp_path):
    path = tmp_path / "cut.csv"
    whole = _lines(40)
    path.write_text(whole + whole.splitlines()[-1][:57] + "\n")  # the 41st line stops in its 14th value
    clip = load_kinect2(path)
    assert clip.meta["cut_short_line"] == 41 and clip.summary()["cut_short_line"] == 41
    assert abs(clip.duration_s - 39 / 30) < 0.05 and np.isfinite(clip.features()).all()
    assert "cut_short_line" not in load_kinect2(KINECT / "wavehand.csv").meta


def _never_tracked(joints: list[int]) -> str:
    out = []
    for line in _lines(40).splitlines():
        vals = line.rstrip(",").split(",")
        for j in joints:
            vals[1 + 4 * j: 1 + 4 * j + 4] = ["0", "0", "0", "0"]
        out.append(",".join(vals) + ",")
    return "\n".join(out) + "\n"


def test_joints_a_capture_never_tracks_are_left_out_unless_the_features_need_them(tmp_path, capsys):
    """An operator seated at a desk: the Kinect never tracks the legs. The arms' features do not need them; before,
    the whole file was refused ("a joint is never tracked")."""
    seated = tmp_path / "seated.csv"
    seated.write_text(_never_tracked([13, 14, 15, 17, 18, 19]))  # the knees, ankles and feet
    clip = load_kinect2(seated)
    whole = load_kinect2(_write(tmp_path / "whole.csv", _lines(40)))
    assert clip.meta["never_tracked"] == ["KneeLeft", "AnkleLeft", "FootLeft", "KneeRight", "AnkleRight", "FootRight"]
    assert clip.meta["tracked_frac"] == 1.0  # every frame has the joints the features take
    np.testing.assert_array_equal(clip.features(), whole.features())  # the arms as the whole capture's
    assert data_main(["inspect", str(seated)]) == 0
    assert "never tracked (left out; the features do not need them): KneeLeft" in capsys.readouterr().out
    no_wrist = tmp_path / "no_wrist.csv"
    no_wrist.write_text(_never_tracked([6]))
    with pytest.raises(DataError, match=r"no_wrist.csv: never tracked in the whole file: WristLeft; the gesture "
                                        r"features need WristLeft \(the shoulders, elbows and wrists"):
        load_kinect2(no_wrist)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_wrist_that_a_glitch_throws_for_a_frame_is_filled_like_an_untracked_one(tmp_path, capsys):
    """A Kinect reports a hidden wrist as tracked at times, where it is not: the wrist and the hand 35 cm off for one
    frame in five places of the real capture. They are filled from the frames around them; before, the robot was
    sent a forearm 82 degrees off."""
    clean = load_kinect2(KINECT / "wavehand.csv")
    lines = (KINECT / "wavehand.csv").read_text().splitlines()
    for k in range(20, len(lines), 30):
        vals = lines[k].rstrip(",").split(",")
        for joint in (10, 11):  # WristRight, HandRight
            for axis, delta in ((1, 0.25), (2, -0.25)):
                vals[1 + 4 * joint + axis] = str(float(vals[1 + 4 * joint + axis]) + delta)
        lines[k] = ",".join(vals) + ","
    path = _write(tmp_path / "glitched.csv", "\n".join(lines) + "\n")
    clip = load_kinect2(path)
    assert clip.meta["glitches"] == 10 and clean.meta["glitches"] == 0
    got, want = clip.features().reshape(-1, 6, 3), clean.features().reshape(-1, 6, 3)
    angle = np.degrees(np.arccos(np.clip((got * want).sum(-1), -1.0, 1.0)))
    assert angle.max() < 20.0, angle.max()  # a frame's motion of the wave, interpolated
    assert data_main(["inspect", str(path)]) == 0
    assert "10 arm joint readings taken for a sensor's glitches" in capsys.readouterr().out
