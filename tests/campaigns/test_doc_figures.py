"""docs/campaigns.md's run-derived numbers are generated (``python bench/doc_figures.py``), never typed:
the generated blocks must be the rendering of ``docs/campaign_figures.json``, and the JSON's
discretisation figures what the code computes now (the campaign figures are checked against the
reduced runs by test_campaign_builtin.py, the friction figures by tests/controller/test_friction_cycle.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.doc_figures import CAMPAIGNS, DATA, discretisation_table, doc_blocks, render_blocks


@pytest.fixture(scope="module")
def data() -> dict:
    return json.loads(Path(DATA).read_text())


def test_generated_blocks_are_the_rendering_of_the_figures(data: dict) -> None:
    blocks = doc_blocks()
    rendered = render_blocks(data)
    assert set(blocks) == set(rendered)
    for name, body in rendered.items():
        assert blocks[name] == body, f"docs/campaigns.md block '{name}' is stale: run python bench/doc_figures.py"
    assert set(data["full"]) == set(CAMPAIGNS) == set(data["reduced"])


def test_every_disagreement_is_listed_with_its_figures(data: dict) -> None:
    block = doc_blocks()["disagreements"]
    for name in CAMPAIGNS:
        for s in data["full"][name]:
            if s["holds"] is False:
                assert f"`{name}`, {s['claim']}: measured {s['measured']}" in block


def test_discretisation_figures_are_current(data: dict) -> None:
    now = discretisation_table()
    assert len(now) == len(data["discretisation"])
    for a, b in zip(data["discretisation"], now):
        assert a["realisation"] == b["realisation"] and a["Ts"] == b["Ts"] and a["states"] == b["states"]
        for key in ("max_db_0.8nyq", "max_deg_0.8nyq", "dc_continuous", "dc_discrete", "nyquist_gain_ratio",
                    "h2", "plain_max_db", "plain_max_deg"):
            assert b[key] == pytest.approx(a[key], rel=1e-6, abs=1e-12), (a["realisation"], a["Ts"], key)
