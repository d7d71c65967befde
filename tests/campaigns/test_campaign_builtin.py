"""The built-in paper campaigns in their reduced form: the paper's statements that hold keep holding,
and the figures docs/campaigns.md quotes are not stale.

The statements are computed by campaigns.summaries from the measured rows, each with a threshold
derived from the paper's own words or numbers. The statements that do not hold are not asserted
here; docs/campaigns.md ("Known disagreements") lists them with their figures (generated) and says
why:

* paper1-fig7 #1: the overshoot ranking of Fig. 7 depends on the speed of the move, which the paper
  does not give (the damping statements #2, #3 hold on every move);
* paper1-fig11 #2: e2 = 0.0443 rad / 22.37 mm to the printed digits (our (63)-(64) gives ours: #1);
* paper1-experiment #1 (PD (65)'s 6e-3 rad / 5 mm: the paper's offset is not given), #7 and #8 (the
  FOC's friction limit cycle in phi1 and phi2 against the paper's 2 mm / 0.2 mm).

Staleness: ``docs/campaign_figures.json`` holds the reduced forms' statements as
``python bench/doc_figures.py`` computed them; every verdict must be the same and every number of the
measured texts within 5 % (rerun the script after a deliberate change).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from campaigns.executors import InlineExecutor
from campaigns.library import load_campaign
from campaigns.runner import run_campaign
from campaigns.summaries import summarise

HOLDING = {
    "paper1-fig7": [0, 2, 3],
    "paper1-fig10": [0, 1, 2, 3],
    "paper1-fig11": [0, 1],
    # 0 and 3 (FOC removes the offset error: 0.2 mm) stopped holding with the warping-corrected
    # discretisation of issue 13 (0.217 mm): docs/campaigns.md "Known disagreements"
    "paper1-experiment": [4, 5, 6, 7],
    "paper1-long-hold": [0, 1, 2],
    "paper2-force": [0, 1, 2, 3],
    "robustness-map": [0, 1],
}
FIGURES = Path(__file__).resolve().parents[2] / "docs" / "campaign_figures.json"


def _numbers(text: str) -> list[float]:
    from bench.doc_figures import numbers

    return numbers(text)


@pytest.mark.parametrize("name", sorted(HOLDING))
def test_reduced_builtin_campaign_reproduces_the_paper(name, tmp_path):
    spec = load_campaign(name, reduced=True)
    res = run_campaign(spec, tmp_path, executor=InlineExecutor())
    assert not res.failed, [r["error"] for r in res.failed]
    statements = summarise(spec.summary, res.rows)
    text = (tmp_path / "summary.txt").read_text()
    for i in HOLDING[name]:
        assert statements[i].holds, f"{name} statement {i} does not hold:\n{text}"
    assert "measured:" in text and "paper:" in text and "threshold:" in text
    for s in statements:
        if s.holds is not None:
            assert s.threshold, f"{name}: statement without its threshold: {s.claim}"
    if s.holds is False:
        assert "[DOES NOT HOLD]" in text
    stored = json.loads(FIGURES.read_text())["reduced"][name]
    assert [d["holds"] for d in stored] == [s.holds for s in statements], (
        f"{name}: verdicts differ from docs/campaign_figures.json: rerun python bench/doc_figures.py")
    for d, s in zip(stored, statements):
        old, new = _numbers(d["measured"]), _numbers(s.measured)
        assert len(old) == len(new), (d["measured"], s.measured)
        for a, b in zip(old, new):
            if math.isfinite(a) and math.isfinite(b):
                assert b == pytest.approx(a, rel=0.05, abs=1e-12), (
                    f"{name}: '{s.claim}' measured {s.measured!r}, docs/campaign_figures.json has "
                    f"{d['measured']!r}: rerun python bench/doc_figures.py")
