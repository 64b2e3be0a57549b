import time

import numpy as np
import pytest

from shared.data.bvh import UNITS_M, forward_kinematics, load_bvh, parse_bvh
from shared.errors import DataError
from shared.features import to_torso_frame
from shared.skeleton import INDEX
from tests.shared.data.bvh_writer import CMU_BODY, write_bvh


@pytest.mark.parametrize("unit", ["m", "cm", "in", "cmu"])
def test_units_detected_from_skeleton_size(tmp_path, unit):
    clip = load_bvh(write_bvh(tmp_path / "a.bvh", {}, 4, unit_m=UNITS_M[unit]))
    assert clip.meta["units"] == unit
    upper = np.linalg.norm(clip.joints[:, INDEX["ElbowLeft"]] - clip.joints[:, INDEX["ShoulderLeft"]], axis=-1)
    np.testing.assert_allclose(upper, 0.29, atol=1e-5)


def test_units_override(tmp_path):
    clip = load_bvh(write_bvh(tmp_path / "a.bvh", {}, 2, unit_m=0.01), units="m")
    assert clip.meta["units"] == "m"
    assert np.linalg.norm(clip.joints[0, INDEX["ElbowLeft"]] - clip.joints[0, INDEX["ShoulderLeft"]]) > 20


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX"])
@pytest.mark.parametrize("six", [False, True])
def test_rotation_orders_and_channel_layouts(tmp_path, order, six):
    frames = 3
    # rotate the left upper arm down by 90 degrees about the forward (Z) axis: the elbow goes below the shoulder
    angles = np.zeros((frames, 3))
    angles[:, order.index("Z")] = -90.0
    clip = load_bvh(write_bvh(tmp_path / "a.bvh", {"LeftArm": angles}, frames, order=order, six_channels=six))
    shoulder, elbow = clip.joints[0, INDEX["ShoulderLeft"]], clip.joints[0, INDEX["ElbowLeft"]]
    np.testing.assert_allclose(elbow - shoulder, [0.0, -0.29, 0.0], atol=1e-6)


def test_rotation_order_matters(tmp_path):
    angles = np.tile([30.0, 40.0, 50.0], (1, 1))
    a = load_bvh(write_bvh(tmp_path / "a.bvh", {"LeftArm": angles}, 1, order="ZXY"))
    b = load_bvh(write_bvh(tmp_path / "b.bvh", {"LeftArm": angles}, 1, order="XYZ"))
    assert not np.allclose(a.joints[0, INDEX["WristLeft"]], b.joints[0, INDEX["WristLeft"]])


def test_fk_matches_hand_computation(tmp_path):
    # ZXY: R = Rz(a) Rx(b) Ry(c); a 90 degree Y rotation of the forearm turns the wrist from +X to -Z
    angles = np.array([[0.0, 0.0, 90.0]])
    motion = parse_bvh(write_bvh(tmp_path / "a.bvh", {"LeftForeArm": angles}, 1, unit_m=1.0).read_text())
    pos = forward_kinematics(motion)[0]
    names = motion.names
    elbow, wrist = pos[names.index("LeftForeArm")], pos[names.index("LeftHand")]
    np.testing.assert_allclose(wrist - elbow, [0.0, 0.0, -0.26], atol=1e-9)


def test_cmu_style_120fps_resampled_to_30(tmp_path):
    frames = 240
    t = np.arange(frames) / 120
    angles = np.stack([40 * np.sin(2 * np.pi * t), np.zeros(frames), np.zeros(frames)], axis=-1)
    path = write_bvh(tmp_path / "cmu.bvh", {"RightArm": angles}, frames, unit_m=UNITS_M["cmu"])
    clip = load_bvh(path, fps=30.0)
    assert clip.fps == 30.0 and clip.meta["source_fps"] == pytest.approx(120.0, rel=1e-4)
    assert clip.frames == 60
    assert clip.mapping is not None and clip.mapping.convention == "cmu"
    hand = np.linalg.norm(clip.joints[:, INDEX["HandRight"]] - clip.joints[:, INDEX["WristRight"]], axis=-1)
    np.testing.assert_allclose(hand, 0.08, atol=1e-4)  # the real hand bone, not the synthesized tip


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda s: s.replace("MOTION", "MOTON"), "unexpected 'MOTON'"),
        (lambda s: s[: s.index("MOTION")], "no MOTION section"),
        (lambda s: s.replace("Frames: 5", "Frames: 9"), "truncated"),
        (lambda s: s.replace("Frames: 5", "Frames: x"), "bad MOTION header"),
        (lambda s: s.replace("CHANNELS 3", "CHANNELS 4", 1), "CHANNELS 4"),
        (lambda s: s.replace("OFFSET", "OFFSET nan", 1), "OFFSET"),
        (lambda s: s.rsplit("\n", 2)[0] + "\n0.0 nan\n", "frame has"),
        (lambda s: "", "no MOTION section"),
    ],
)
def test_malformed_files_name_file_and_line(tmp_path, mutate, message):
    good = write_bvh(tmp_path / "good.bvh", {}, 5).read_text()
    bad = tmp_path / "bad.bvh"
    bad.write_text(mutate(good))
    with pytest.raises(DataError, match=message) as info:
        load_bvh(bad)
    assert "bad.bvh" in str(info.value)


def test_nan_in_frame_reports_its_line(tmp_path):
    text = write_bvh(tmp_path / "good.bvh", {}, 5).read_text().splitlines()
    values = text[-2].split()
    values[3] = "nan"
    text[-2] = " ".join(values)
    bad = tmp_path / "nan.bvh"
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(DataError, match=rf"nan.bvh:{len(text) - 1}: non-finite"):
        load_bvh(bad)


def test_skeleton_without_arms_names_missing_joints(tmp_path):
    body = [("Hips", None, (0, 1, 0)), ("Spine", "Hips", (0, 0.3, 0)), ("Head", "Spine", (0, 0.3, 0))]
    path = write_bvh(tmp_path / "noarms.bvh", {}, 2, body=body)
    with pytest.raises(DataError, match="ShoulderLeft"):
        load_bvh(path)


def test_missing_file():
    with pytest.raises(DataError, match="cannot read"):
        load_bvh("/nonexistent/x.bvh")


def test_bandai_wave_right(bandai):
    clip = load_bvh(bandai / "dataset-2_wave-right-hand_normal_001.bvh")
    s = clip.summary()
    assert s["fps"] == 30.0 and s["frames"] == 187 and s["units"] == "cm"
    for side in "lr":
        assert 0.2 <= s["limb_lengths_m"][f"upper_arm_{side}"] <= 0.35
        assert 0.18 <= s["limb_lengths_m"][f"forearm_{side}"] <= 0.3
    assert s["hand_above_shoulder_frac"] > 0.5
    local = to_torso_frame(clip.joints)
    # it is the right hand that waves
    assert (local[:, INDEX["HandRight"], 1] > 0).mean() > 0.5 > (local[:, INDEX["HandLeft"], 1] > 0).mean()


def test_all_bandai_files_load_quickly(bandai):
    files = sorted(bandai.glob("*.bvh"))
    assert len(files) == 343
    start = time.perf_counter()
    clips = [load_bvh(f) for f in files]
    elapsed = time.perf_counter() - start
    assert elapsed < 60, f"{elapsed:.1f} s"
    assert all(np.isfinite(c.features()).all() for c in clips)


_MIXAMO = {name: f"mixamorig:{name}" for name, _, _ in CMU_BODY}
_BIOVISION = {"Spine": "Chest", **{f"{s}{a}": f"{s}{b}" for s in ("Left", "Right") for a, b in (
    ("Shoulder", "Collar"), ("Arm", "Shoulder"), ("ForeArm", "Elbow"), ("Hand", "Wrist"), ("HandIndex1", "Hand"),
    ("UpLeg", "Hip"), ("Leg", "Knee"), ("Foot", "Ankle"), ("ToeBase", "Toe"))}}
_DAZ = {"Hips": "hip", "Spine": "abdomen", "Neck": "neck", "Head": "head",
        **{f"{s}{a}": f"{s[0].lower()}{b}" for s in ("Left", "Right") for a, b in (
            ("Shoulder", "Collar"), ("Arm", "Shldr"), ("ForeArm", "ForeArm"), ("Hand", "Hand"),
            ("HandIndex1", "Mid1"), ("UpLeg", "Thigh"), ("Leg", "Shin"), ("Foot", "Foot"), ("ToeBase", "Toe"))}}


_BIPED = {"Hips": "Bip01 Pelvis", "Spine": "Bip01 Spine", "Neck": "Bip01 Neck", "Head": "Bip01 Head",
          **{f"{s}{a}": f"Bip01 {s[0]} {b}" for s in ("Left", "Right") for a, b in (
              ("Shoulder", "Clavicle"), ("Arm", "UpperArm"), ("ForeArm", "Forearm"), ("Hand", "Hand"),
              ("HandIndex1", "Finger2"), ("UpLeg", "Thigh"), ("Leg", "Calf"), ("Foot", "Foot"), ("ToeBase", "Toe0"))}}


@pytest.mark.parametrize(("convention", "names"), [("cmu", _MIXAMO), ("biovision", _BIOVISION), ("daz", _DAZ),
                                                   ("biped", _BIPED)])
def test_other_exporters_names_give_the_same_features(tmp_path, convention, names):
    """Mixamo's names (a "mixamorig:" namespace), the classic Biovision ones (the shoulder joint is "LeftShoulder"
    after a "LeftCollar", where CMU's "LeftShoulder" is the collar), DAZ / Second Life's and 3ds Max Biped's: the
    same motion as the CMU-named file, feature for feature. Before 2026-12-24 none of them mapped an arm."""
    frames = 60
    t = np.arange(frames) / 30
    angles = {"LeftArm": np.stack([50 * np.sin(2 * np.pi * t), 20 * np.cos(np.pi * t), np.zeros(frames)], -1),
              "RightForeArm": np.stack([np.zeros(frames), 60 * np.sin(np.pi * t), np.zeros(frames)], -1)}
    cmu = load_bvh(write_bvh(tmp_path / "cmu.bvh", angles, frames, frame_time_s=1 / 30), fps=30.0)
    body = [(names.get(n, n), None if p is None else names.get(p, p), off) for n, p, off in CMU_BODY]
    renamed = {names.get(n, n): a for n, a in angles.items()}
    clip = load_bvh(write_bvh(tmp_path / "other.bvh", renamed, frames, frame_time_s=1 / 30, body=body), fps=30.0)
    assert clip.mapping is not None and clip.mapping.convention == convention
    # every limb, the hands too (DAZ has no hand joint: its tip is placed along the forearm, where CMU's hand is here)
    np.testing.assert_allclose(clip.features(), cmu.features(), atol=1e-9)
