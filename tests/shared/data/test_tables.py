import numpy as np
import pytest

from shared.data.msrc import load_msrc12
from shared.data.openface import load_openface
from shared.data.synth_gestures import GestureSynth, Segment, Subject
from shared.errors import DataError
from shared.features import limb_vectors
from shared.skeleton import INDEX


def _msrc_lines(joints, t_s, sep=" ", untracked=()):
    lines = []
    for k, (t, frame) in enumerate(zip(t_s, joints, strict=True)):
        vals = [f"{t:.4f}"]
        for j, p in enumerate(frame):
            state = 0 if (k, j) in untracked else 2
            vals += [f"{p[0]:.5f}", f"{p[1]:.5f}", f"{p[2]:.5f}", str(state)]
        lines.append(sep.join(vals))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("sep", [" ", ","])
def test_msrc12_loads_resamples_and_interpolates_untracked(tmp_path, sep):
    clip = GestureSynth().clip([Segment("wave_right", 3.0)], Subject(), np.random.default_rng(0), noisy=False)
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.028, 0.038, clip.frames))
    path = tmp_path / "a.csv"
    path.write_text(_msrc_lines(clip.joints, t, sep, untracked={(10, INDEX["WristRight"])}))
    loaded = load_msrc12(path, fps=30.0)
    assert loaded.format == "msrc12" and loaded.fps == 30.0
    assert abs(loaded.duration_s - (t[-1] - t[0])) < 0.05
    assert np.isfinite(loaded.features()).all()
    assert abs(np.linalg.norm(limb_vectors(loaded.joints), axis=-1).mean() - np.sqrt(6)) < 1e-9


def test_msrc12_wrong_columns_names_line(tmp_path):
    path = tmp_path / "bad.csv"
    row = " ".join(["1"] * 80)
    path.write_text(f"0.0 {row}\n0.03 1 2 3\n0.06 {row}\n")  # a short row before others: no cut-off end
    with pytest.raises(DataError, match=r"bad.csv:2: row has 4 values, expected 81"):
        load_msrc12(path)
    path.write_text(f"0.0 {row}\n0.03 1 2 3\n")  # ... at the end, cut off, it leaves one frame: too few
    with pytest.raises(DataError, match=r"bad.csv: 1 frame; a recording needs at least 2"):
        load_msrc12(path)


def test_msrc12_nan_and_empty(tmp_path):
    path = tmp_path / "nan.csv"
    path.write_text("0.0 " + " ".join(["nan"] * 80) + "\n")
    with pytest.raises(DataError, match=r"nan.csv:1: non-finite"):
        load_msrc12(path)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(DataError, match="no data rows"):
        load_msrc12(empty)


def _openface(path, n=40, with_3d=True, success=None):
    rng = np.random.default_rng(0)
    cols = ["frame", " face_id", " timestamp", " confidence", " success"]
    cols += [f" x_{i}" for i in range(68)] + [f" y_{i}" for i in range(68)]
    if with_3d:
        cols += [f" {a}_{i}" for a in "XYZ" for i in range(68)]
    rows = []
    for k in range(n):
        ok = 1 if success is None else success[k]
        vals = [k + 1, 0, k / 30, 0.98, ok, *list(rng.uniform(100, 300, 136))]
        if with_3d:
            vals += list(rng.uniform(-50, 50, 204))
        rows.append(", ".join(str(v) for v in vals))
    path.write_text(",".join(cols) + "\n" + "\n".join(rows) + "\n")
    return path


def test_openface_loads_landmarks(tmp_path):
    face = load_openface(_openface(tmp_path / "f.csv"))
    assert face.landmarks.shape == (40, 68, 2)
    face2 = load_openface(_openface(tmp_path / "g.csv", with_3d=False, success=[1] * 20 + [0] * 20))
    assert face2.landmarks.shape[0] < 40


def test_openface_missing_columns(tmp_path):
    path = tmp_path / "f.csv"
    path.write_text("frame, timestamp, x_0, y_0\n1, 0.0, 1, 2\n")
    with pytest.raises(DataError, match="not an OpenFace CSV: its header lacks 134 of the 136"):
        load_openface(path)
    video = tmp_path / "face.mp4"  # a video given as a file: the error names the flag that tracks one
    video.write_bytes(b"\x00\x00\x00\x18ftypmp42")
    with pytest.raises(DataError, match="--face video:PATH"):
        load_openface(video)
