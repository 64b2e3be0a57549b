"""The report regenerates exactly from the committed results, and its placeholders read them."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments.report import expand, lookup, render

ROOT = Path(__file__).resolve().parents[2]


def test_results_md_is_exactly_what_the_committed_json_gives():
    text = render(ROOT / "experiments/results", ROOT / "experiments/NOTES.md", rel="results", figures=False)
    assert text == (ROOT / "experiments/RESULTS.md").read_text(), "run `plbm-lab report` and commit RESULTS.md"
    assert "{{" not in text


def test_placeholders():
    data = {"bandai": {"dropout": {"results": {"D": {"0.5": {"mse": {"median": 0.25}}}}, "tuned": {"v": [1, 2]}}}}
    assert lookup(data, "bandai.dropout.results.D.0.5.mse.median") == 0.25
    text = "{{bandai.dropout.results.D.0.5.mse.median|.2f}} / {{bandai.dropout.tuned.v|len}}"
    assert expand(text, data) == "0.25 / 2"
    assert expand("{{bandai.dropout.results.D.0.5.mse.median / bandai.dropout.results.D.0.5.mse.median|g}}x",
                  data) == "1x"
    with pytest.raises(KeyError, match=r"no 'bandai\.dropout\.results\.E'"):
        lookup(data, "bandai.dropout.results.E.0.5.mse.median")
