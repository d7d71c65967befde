"""The built-in paper campaigns in their reduced form: the paper's qualitative statements hold.

The statements are computed by campaigns.summaries from the measured rows. Where our simulation
disagrees with a paper statement, the statement is not asserted here and the disagreement is
documented in docs/campaigns.md ("Known disagreements"):

* paper1-fig7 #1: the overshoot ranking of Fig. 7 ((56) and (59) lowest) depends on the speed of
  the move, which the paper does not give; it does not hold on the fastest move that keeps the
  1.2 V amplifiers out of saturation (the damping statements #2, #3 hold on every move).

paper1-experiment #6 (FOC's residual vibration smaller in phi2 than in phi1) holds, by a smaller
ratio than the paper's; the docs give both.
"""

from __future__ import annotations

import pytest

from campaigns.executors import InlineExecutor
from campaigns.library import load_campaign
from campaigns.runner import run_campaign
from campaigns.summaries import summarise

HOLDING = {
    "paper1-fig7": [0, 2, 3],
    "paper1-fig10": [0, 1, 2, 3],
    "paper1-fig11": [0, 1, 2],
    "paper1-experiment": [0, 1, 2, 3, 4, 5, 6],
    "paper2-force": [0, 1, 2, 3],
    "robustness-map": [0, 1],
}


@pytest.mark.parametrize("name", sorted(HOLDING))
def test_reduced_builtin_campaign_reproduces_the_paper(name, tmp_path):
    spec = load_campaign(name, reduced=True)
    res = run_campaign(spec, tmp_path, executor=InlineExecutor())
    assert not res.failed, [r["error"] for r in res.failed]
    statements = summarise(spec.summary, res.rows)
    text = (tmp_path / "summary.txt").read_text()
    for i in HOLDING[name]:
        assert statements[i].holds, f"{name} statement {i} does not hold:\n{text}"
    assert "measured:" in text and "paper:" in text
