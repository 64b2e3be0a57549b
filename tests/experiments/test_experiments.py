"""Reduced runs of the paper's experiments (seconds, not minutes): the same code as the full runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.association import run_association
from experiments.collision import Commanded, joint_targets, run_collision, safety_figures
from experiments.dropout import reception_mask, run_dropout
from experiments.paper import SIGNALS, paper_sequences, split_report, synthetic_sequences, validation_sequences
from experiments.reconstruct import anchored_transition_delay, reconstruct, transition_figure
from shared.boundary import DEFAULT_BOUNDARY
from shared.errors import ConfigError
from shared.models.bundle import Models
from shared.policies import ReactiveClamp
from shared.search import SearchConfig


@pytest.fixture(scope="module")
def models():
    return Models.load()


@pytest.fixture(scope="module")
def seqs(models):
    return paper_sequences(models, max_sequences=2, seconds=12)


def test_reception_mask_is_bernoulli_and_seeded():
    m = reception_mask(0.3, seed=1, replica=0, frames=5000)
    assert 0.27 < m.mean() < 0.33 and m[0]
    assert (m == reception_mask(0.3, 1, 0, 5000)).all() and not (m == reception_mask(0.3, 1, 1, 5000)).all()


def test_dropout_reduced(models, seqs, tmp_path):
    val = validation_sequences(models, None, n=2, seconds=8)
    r = run_dropout(models, seqs, val, (0.5,), replicas=1, seed=0, out=tmp_path, progress=False)
    assert set(r["results"]) == set(SIGNALS)
    assert {"mse", "mse_dtw", "lag_frames", "jerk", "ldlj", "sparc", "mse_clean"} <= set(r["results"]["D"]["0.5"])
    assert set(r["results"]["D"]["0.5"]["jerk"]) == {"min", "q1", "median", "q3", "max"}
    med = {s: {m: v["median"] for m, v in r["results"][s]["0.5"].items()} for s in SIGNALS}
    assert med["D"]["jerk"] < med["E"]["jerk"]
    assert med["B"]["mse_dtw"] < 0.3  # far below the mean pose's ~1
    assert med["B"]["mse"] >= med["B"]["mse_dtw"]  # alignment can only hide error
    assert med["E_buffered"]["lag_frames"] >= 1  # the play-out delay shows as lag
    assert med["E_1euro"]["jerk"] < med["E"]["jerk"]  # the filter smooths what the holds make jerky
    assert med["A"]["mse_clean"] > 0  # the synthetic truth carries sensor noise; the clean truth does not
    assert med["B"]["lag_frames"] > med["E"]["lag_frames"]  # the style window costs delay; DTW would hide it
    assert r["tuned"]["objective"] == "mse_clean" and r["tuned"]["validation"] == [s.name for s in val]
    assert r["splits"]["test_unseen"] and not set(r["tuned"]["validation"]) & set(r["sequences"])
    assert set(r["frontier"]["points"]) == set(SIGNALS) and len(r["frontier"]["E_1euro_sweep"]) >= 4
    for key in ("json", "csv", "fig14", "fig15", "frontier"):
        assert (tmp_path / r["files"][key].split("/")[-1]).exists()
    assert json.loads((tmp_path / "dropout.json").read_text())["results"]["A"]["0.5"]["mse"]["max"] == 0.0
    if "anchored" in r["results"]:  # the anchored mode's targets, each from the medians
        t = r["anchored_targets"]["0.5"]
        best = min(med[b]["mse"] for b in ("E", "extrapolate", "kalman"))
        assert t["mse_over_best_pose_baseline"] == round(med["anchored"]["mse"] / best, 3)
        assert r["checks"]["anchored_mse_at_most_best_pose_baseline"] == (med["anchored"]["mse"] <= best)
        target = max(0.5 * med["kalman"]["jerk"], 1.5 * med["A"]["jerk"])
        assert r["checks"]["anchored_jerk_within_target"] == (med["anchored"]["jerk"] <= target)
        rivals = [s for s in SIGNALS if s not in ("A", "B", "anchored")]
        assert set(t["dominated_by"]) >= {s for s in rivals if med[s]["mse"] <= med["anchored"]["mse"]
                                          and med[s]["jerk"] <= med["anchored"]["jerk"]}
        assert r["checks"]["anchored_lag_at_most_1_for_p_ge_0.5"] == (med["anchored"]["lag_frames"] <= 1)
        assert "mse_clean_at_most_every_other" in t  # a synthetic truth knows its noise-free motion


def test_a_test_clip_cannot_be_tuned_on(models, seqs):
    with pytest.raises(ConfigError, match="both test and validation"):
        split_report(models, seqs, seqs[:1])


def test_collision_reduced(models, seqs, tmp_path):
    r = run_collision(models, seqs[:1], replicas=1, out=tmp_path, progress=False,
                      search=SearchConfig(budget_ms=None, max_iterations=6))
    res = r["results"]
    assert res["plbm"]["crossings_pre_clamp"]["max"] > 0  # unconstrained motion really crosses the boundary
    assert res["reactive"]["crossings_pre_clamp"]["max"] > 0 and res["reactive"]["clamp_ticks"]["max"] > 0
    assert res["plbm_ea"]["crossings_pre_clamp"]["median"] < res["plbm"]["crossings_pre_clamp"]["median"]
    for name in ("plbm", "plbm_ea", "reactive"):
        assert {"executed_collision_points", "contacts_table", "contacts_audience", "contacts_self",
                "mse", "lag_frames"} <= set(res[name])
    assert res["plbm_ea"]["jerk"]["median"] < res["reactive"]["jerk"]["median"]
    assert r["search"]["replans"] > 0


def test_crossings_pre_clamp_count_a_command_the_clamp_then_fixes(models):
    """A figure that can fail: the clamp leaves the command inside, the count before it still sees the crossing."""
    rest = np.tile([0.0, -1.0, 0.0], 6)
    up = rest.copy()
    up[9:18] = np.tile([0.0, 1.0, 0.0], 3)  # the right arm straight up, over the box's ceiling
    poses = np.stack([rest, rest, up, up, rest])
    clamp = ReactiveClamp(DEFAULT_BOUNDARY, rest)
    clamped = [clamp(p) for p in poses]
    commanded = np.stack([c[0] for c in clamped])
    q, _, run = joint_targets(commanded)
    figures = safety_figures(Commanded(commanded, poses, np.array([c[1] for c in clamped]), q, execution=run),
                             DEFAULT_BOUNDARY, mujoco=True)
    assert figures["crossings_pre_clamp"] > 0 and figures["crossing_ticks"] == 2 and figures["clamp_ticks"] == 2
    assert figures["executed_collision_points"] == 0  # what executed stayed inside


def test_associator_reduced(models, tmp_path):
    seqs = synthetic_sequences(models, 2)
    others = synthetic_sequences(models, 2, session=1)
    assert seqs[0].name != others[0].name and seqs[0].z_g.shape[1] == others[0].z_g.shape[1]
    seqs, others = ([s.trimmed(600) for s in ss] for ss in (seqs, others))  # 12 s hold too few gestures to learn
    r = run_association(models, seqs, others, replicas=2, out=tmp_path, progress=False)
    assert r["checks"]["recalled_online_beats_random_node"]
    assert r["checks"]["recalled_cross_beats_session_mean"]  # what was learned in another session of the situation
    res = r["results"]
    assert res["recalled_in_sample"]["mse"]["median"] <= res["recalled_online"]["mse"]["median"]
    assert r["pruning"]["nodes_before"] >= r["pruning"]["nodes_after"] > 0


def test_reconstruction_beats_the_mean_pose_and_is_smoother(models, seqs):
    for s in seqs:
        _, m = reconstruct(s.features, models)
        assert m["mse_dtw"] < 0.25 * m["mse_dtw_mean_pose"]
        assert m["mse"] < m["mse_mean_pose"] and m["mse"] >= m["mse_dtw"]
        assert 0 <= m["lag_frames"] <= 25
        assert m["jerk_decoded"] < m["jerk_truth"]


def test_recency_pooling_follows_a_change_of_gesture_within_8_frames(tmp_path):
    """Fig. 11b's transition delay: the shipped mean-pooled encoder and the same weights pooled by recency."""
    mean, recency = Models.load("mocap").gesture_encoder, Models.load("mocap.recency").gesture_encoder
    assert recency.config.pooling == "recency" and np.array_equal(recency.w_temporal, mean.w_temporal)
    for styles in (("wave_right", "beat"), ("beat", "wave_right")):
        slow = transition_figure(mean, tmp_path / "mean.png", styles)["transition_delay_frames"]
        fast = transition_figure(recency, tmp_path / "recency.png", styles)["transition_delay_frames"]
        assert 0 <= fast <= 8 < slow, (styles, fast, slow)


def test_the_default_pair_pools_by_recency_and_finds_its_anchored_decoder():
    """The live robot's default: the recency pair, which keeps the `mocap` decoders (its anchored one too)."""
    m = Models.load()
    assert m.names[0] == "mocap.recency" and m.gesture_encoder.config.pooling == "recency"
    assert m.anchored is not None and np.array_equal(m.anchored.w_gates, Models.load("mocap").anchored.w_gates)


def test_anchored_mode_follows_a_change_of_gesture_when_frames_arrive():
    """`transition_delay_frames_anchored`: the anchored command's lag behind the truth after Fig. 11b's switch; it
    follows the received poses, and falls behind when most frames are lost."""
    m = Models.load()
    assert anchored_transition_delay(m) == 0
    assert anchored_transition_delay(m, p_connect=0.5) <= 1
    assert anchored_transition_delay(m, p_connect=0.2) > 1


def test_decoder_settles_into_a_style_from_a_wrong_start(models):
    """Paper Fig. 11c: from another style's pose, the decoder takes on the style's dynamics within 2 s."""
    from shared.data.synth_gestures import GestureSynth, Segment, Subject
    from shared.metrics import mse_dtw

    enc, dec = models.gesture_encoder, models.decoder
    rng = np.random.default_rng(4)
    clips = {s: GestureSynth().clip([Segment(s, 6.0)], Subject(), rng, noisy=False).features()
             for s in ("wave_right", "circle", "shrug", "wave_both")}
    settled = 0
    for style, feats in clips.items():
        z = enc.encode_sequence(feats)
        truth = dec.pose_std.apply(feats)
        wrong = next(f for s, f in clips.items() if s != style)
        out = dec.decode(z[60:], dec.pose_std.apply(wrong[:5]))
        after = slice(60, 120)  # 2-4 s after the wrong start
        own = mse_dtw(out[after], truth[60:][after])
        others = min(mse_dtw(out[after], dec.pose_std.apply(f)[60:][after]) for s, f in clips.items() if s != style)
        settled += own < 0.5 * others
    assert settled >= 3


@pytest.mark.parametrize(("argv", "message"), [
    (["dropout", "--p-connect", "1.5", "0"], "--p-connect values must lie in (0, 1], got [1.5, 0.0]"),
    (["dropout", "--replicas", "0"], "--replicas must be at least 1, got 0"),
    (["follow", "--p-connect", "0"], "--p-connect values must lie in (0, 1], got [0.0]"),
    (["collision", "--max-sequences", "0"], "--max-sequences must be at least 1, got 0"),
    (["collision", "--seconds", "-1"], "--seconds must be positive (or None to use whole sequences), got -1"),
    (["associator", "--sequences", "0"], "--sequences must be at least 1, got 0"),
    (["demo", "--loss-rate", "3"], "--loss-rate must lie in [0, 1], got 3.0"),
    (["scale", "--sessions", "0"], "--sessions must be one or more counts of at least 1, got [0]"),
    (["soak", "--minutes", "-1"], "--minutes must be positive, got -1"),
    (["linkloss", "--loss", "150"], "--loss must be one or more percentages 0-100, got [150]"),
    (["predictability", "--lags", "0"], "--lags must be at least 1, got 0"),
    (["report", "--collect", "/no/such/run"], "--collect /no/such/run: no such folder"),
    (["dropout", "--out", "/proc/plbm"], "--out /proc/plbm: cannot write there (No such file or directory)"),
    (["report", "--out", "/proc/plbm/RESULTS.md"],
     "--out /proc/plbm/RESULTS.md: cannot write there (No such file or directory)"),
])
def test_the_labs_bad_flags_are_one_clear_line_before_any_work(argv, message, capsys):
    from experiments.cli import main

    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"plbm-lab: error: {message}"


def test_follow_reduced(models, seqs, tmp_path):
    """The executed motion by mode: anchored's command follows the received poses, style's decodes the style alone;
    the safety figures are counted on what the MuJoCo robot executed."""
    from experiments.follow import run_follow

    val = validation_sequences(models, None, n=2, seconds=8)
    r = run_follow(models, seqs[:1], val, (1.0, 0.5), replicas=1, out=tmp_path, progress=False,
                   search=SearchConfig(budget_ms=None, max_iterations=6))
    res = r["results"]
    assert set(res) == {"style", "anchored", "kalman_clamp"}
    for name in res:
        assert res[name]["1"]["executed_mse"]["median"] > 0 and res[name]["0.5"]["executed_jerk"]["median"] > 0
    assert res["anchored"]["1"]["command_mse"]["median"] < res["style"]["1"]["command_mse"]["median"]
    wins = [v["more_accurate"] for v in r["per_p"].values()]
    assert r["winner"] == max(("style", "anchored"), key=wins.count)
    assert r["checks"]["anchored_zero_executed_collisions_and_contacts"]
    assert json.loads((tmp_path / "follow.json").read_text())["winner"] == r["winner"]


def test_the_scale_target_compares_every_condition_with_a_single_session():
    """`plbm-lab scale`'s verdict: each condition's p99 (over all its frames) over one session's, the slowest
    session's beside it, the most sessions' ratio, and the most sessions carried within 2x (up to the first condition
    past it); without a single session nothing is judged, and a condition with no frame fails."""
    from experiments.scale import judge

    def rows(*p99s: tuple[int, float | None]) -> list[dict[str, object]]:
        return [{"sessions": n, "transport_ms_p99": p, "transport_ms_p99_worst_session": None if p is None else 2 * p,
                 "frames_wrong_session": 0} for n, p in p99s]

    got = rows((1, 0.7), (2, 1.3), (4, 1.5), (8, 5.6))
    r = judge(got)
    assert [row["p99_over_one"] for row in got] == [1.0, 1.857, 2.143, 8.0]
    assert [row["worst_p99_over_one"] for row in got] == [2.0, 3.714, 4.286, 16.0]  # over the pooled single p99
    assert r["p99_ratio_most_over_one"] == 8.0 and r["checks"]["p99_at_most_2x"] is False
    assert r["worst_session_p99_ratio_most_over_one"] == 16.0
    assert r["sessions_within_2x"] == 2  # 4 sessions were past 2x already
    assert judge(rows((1, 0.7), (8, 1.2)))["checks"] == {"p99_at_most_2x": True, "no_frame_crossed_sessions": True}
    silent = judge(rows((1, 0.7), (8, None)))  # no frame reached a robot: no latency to be within anything
    assert silent["checks"]["p99_at_most_2x"] is False and silent["sessions_within_2x"] == 1
    assert silent["p99_ratio_most_over_one"] is None
    alone = judge(rows((4, 1.0), (8, 1.5)))
    assert alone["p99_ratio_most_over_one"] is None and alone["checks"]["p99_at_most_2x"] is None
    assert alone["sessions_within_2x"] is None


def test_the_soaks_growth_rate_tells_a_leak_from_a_filling_start():
    from experiments.soak import growth

    t = np.arange(0.0, 1800.0, 10.0)
    leak = [(s, 100.0 + 0.01 * s) for s in t]  # 36 MB an hour, all along
    filling = [(s, 100.0 + 20.0 * min(1.0, s / 300.0)) for s in t]  # 20 MB in the first 5 minutes, then flat
    got = growth(leak)
    assert got["warm_rate_mb_per_h"] == pytest.approx(36.0, abs=0.1)
    assert got["start_mb"] == pytest.approx(100.3, abs=0.1) and got["growth_mb"] == pytest.approx(17.6, abs=0.2)
    flat = growth(filling)
    assert flat["growth_mb"] == pytest.approx(19.0, abs=1.0) and flat["warm_rate_mb_per_h"] == pytest.approx(0.0)
    assert flat["max_mb"] == 120.0


def test_the_lossy_links_rules_drop_the_share_asked_each_way_and_nothing_at_zero():
    from experiments.linkloss import Pair, loss_rules

    pair = Pair.for_process(123)
    assert (pair.netns, pair.host_if, pair.ns_if) == ("plbm-loss-00123", "plbm00123a", "plbm00123b")
    assert len(pair.host_if) <= 15  # Linux's limit on an interface's name
    assert loss_rules(pair, 0) == [["add", "table", "inet", "plbm_linkloss"]]
    rules = [" ".join(r) for r in loss_rules(pair, 10)]
    assert "add rule inet plbm_linkloss out oifname plbm00123a numgen random mod 100 lt 10 drop" in rules
    assert "add rule inet plbm_linkloss in iifname plbm00123a numgen random mod 100 lt 10 drop" in rules


def test_linkloss_without_root_says_what_it_needs(monkeypatch, capsys, tmp_path):
    import os

    from experiments.cli import main

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert main(["linkloss", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "plbm-lab: error: linkloss: it needs root (network namespaces and nftables)")
