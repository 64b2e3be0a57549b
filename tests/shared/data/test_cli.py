import json

from shared.data.cli import main


def test_inspect_json_on_bandai(bandai, capsys):
    assert main(["inspect", str(bandai / "dataset-2_wave-right-hand_normal_001.bvh"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("format", "fps", "frames", "duration_s", "joints_mapped", "joints_missing", "limb_lengths_m",
                "hand_above_shoulder_frac"):
        assert key in report
    assert report["fps"] == 30 and report["frames"] == 187
    assert set(report["limb_lengths_m"]) == {"upper_arm_l", "upper_arm_r", "forearm_l", "forearm_r"}


def test_synth_convert_inspect_round_trip(tmp_path, capsys):
    out = tmp_path / "g.npz"
    assert main(["synth", "--kind", "gestures", "--seed", "1", "--n", "2", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["sequences"] == 2
    assert main(["inspect", str(out), "--json"]) == 0
    reports = json.loads(capsys.readouterr().out)
    assert len(reports) == 2 and reports[0]["format"] == "synthetic"
    assert main(["synth", "--kind", "expression", "--n", "1", "--out", str(tmp_path / "e.npz")]) == 0


def test_bad_file_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("plbm-data: error:") and "bad.bvh" in err and "Traceback" not in err
    assert main(["inspect", str(tmp_path / "missing.bvh")]) == 2
    assert "no such file" in capsys.readouterr().err
