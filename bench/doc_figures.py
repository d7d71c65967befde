"""Generate every run-derived number docs/campaigns.md quotes (issue 13: no typed figures).

``python bench/doc_figures.py`` runs the built-in paper campaigns (full forms, then the reduced CI
forms), the discretisation of every FOC realisation at Ts = 1 and 2 ms and the friction-cycle
validation, writes them to ``docs/campaign_figures.json`` and rewrites the blocks of
``docs/campaigns.md`` between ``<!-- figures:NAME -->`` and ``<!-- /figures:NAME -->``.

Staleness is caught by tests: ``tests/campaigns/test_doc_figures.py`` checks that the blocks are the
rendering of the JSON and that the discretisation figures are what the code computes now;
``tests/campaigns/test_campaign_builtin.py`` checks that the reduced runs still give the JSON's
reduced figures (verdicts exactly, numbers within 5 %); ``tests/controller/test_friction_cycle.py``
validates the friction figures' simulation. When one fails after a deliberate change, rerun this
script (about 2 minutes on 2 cores: ``--workers``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DOC = ROOT / "docs" / "campaigns.md"
DATA = ROOT / "docs" / "campaign_figures.json"
#: The built-in campaigns whose summaries the docs quote.
CAMPAIGNS = ("paper1-fig7", "paper1-fig10", "paper1-fig11", "paper1-experiment", "paper1-long-hold",
             "paper2-force", "robustness-map")
NUMBER = re.compile(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?")


def run_summaries(reduced: bool, workers: int = 2) -> dict[str, list[dict[str, Any]]]:
    """The statements of every built-in paper campaign (``claim``, ``measured``, ``holds``, ``threshold``)."""
    from campaigns.library import load_campaign
    from campaigns.runner import run_campaign

    out: dict[str, list[dict[str, Any]]] = {}
    tmp = Path(tempfile.mkdtemp(prefix="flexlink-doc-figures-"))
    try:
        for name in CAMPAIGNS:
            spec = load_campaign(name, reduced=reduced)
            run_campaign(spec, tmp / name, workers=workers)
            out[name] = json.loads((tmp / name / "summary.json").read_text())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def discretisation_table() -> list[dict[str, Any]]:
    """Errors of the deployed discretisation of every FOC realisation at Ts = 1 and 2 ms (phi20* = pi/8),
    and those of plain Tustin pre-warped at ``w_c`` (what the warping correction replaces)."""
    from controller.deployment import realise_outer
    from controller.registry import outer_design

    rows = []
    for real in ("invfreqs", "oustaloup", "refined-oustaloup", "paper-eq66"):
        for ts in (1e-3, 2e-3):
            design = outer_design("foc", math.pi / 8, realisation=real)
            r = realise_outer(design, ts)
            e = r.errors
            plain = realise_outer(design, ts, warp_correction=False, check=False).errors
            rows.append({"realisation": real, "Ts": ts, "states": r.discrete.order,
                         "correction_order": e.correction_order,
                         "max_db_0.8nyq": e.max_magnitude_error_db, "max_deg_0.8nyq": e.max_phase_error_deg,
                         "dc_continuous": e.dc_gain_continuous, "dc_discrete": e.dc_gain_discrete,
                         "nyquist_gain_ratio": e.nyquist_gain_ratio, "h2": e.h2_norm_discrete,
                         "plain_h2": plain.h2_norm_discrete, "plain_max_db": plain.max_magnitude_error_db,
                         "plain_max_deg": plain.max_phase_error_deg})
    return rows


def friction_table(duration: float = 420.0) -> dict[str, Any]:
    """`bench.friction_cycle.figures` (hold validation and the experiment with and without the remedy)."""
    from bench.friction_cycle import figures

    res = figures(duration, experiment=True)
    res.pop("wall_s", None)
    return res


def _g(x: Any, fmt: str = ".3g") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _tag(s: dict[str, Any]) -> str:
    return "info" if s["holds"] is None else ("holds" if s["holds"] else "DOES NOT HOLD")


def render_blocks(data: dict[str, Any]) -> dict[str, str]:
    """Markdown of every generated block of docs/campaigns.md."""
    full = data["full"]
    blocks: dict[str, str] = {}
    fig10 = full["paper1-fig10"][:2]
    blocks["summary-example"] = "```text\n" + "\n".join(
        f"[{_tag(s)}] {s['claim']}\n    measured:  {s['measured']}\n    paper:     {s['paper']}\n"
        f"    threshold: {s['threshold']}" for s in fig10) + "\n```"
    lines = []
    for name in CAMPAIGNS:
        lines.append(f"* `{name}`:")
        for s in full[name]:
            lines.append(f"  * [{_tag(s)}] {s['claim']}: {s['measured']}")
    blocks["measured"] = "\n".join(lines)
    dis = []
    for name in CAMPAIGNS:
        for s in full[name]:
            if s["holds"] is False:
                dis.append(f"* `{name}`, {s['claim']}: measured {s['measured']}; threshold: {s['threshold']}")
    blocks["disagreements"] = "\n".join(dis) if dis else "* none"
    head = ("| realisation | Ts [ms] | states (correction order) | max dB, 0.01 rad/s - 0.8 Nyquist | max deg, "
            "same | DC gain continuous / discrete | max gain ratio, 0.8 Nyquist - Nyquist | H2 norm | plain Tustin: "
            "H2 norm, max dB / deg |\n|---|---|---|---|---|---|---|---|---|")
    rows = [f"| {r['realisation']} | {1e3 * r['Ts']:g} | {r['states']} ({r['correction_order']}) | "
            f"{_g(r['max_db_0.8nyq'], '.3f')} | {_g(r['max_deg_0.8nyq'], '.2f')} | "
            f"{_g(r['dc_continuous'])} / {_g(r['dc_discrete'])} | {_g(r['nyquist_gain_ratio'], '.2f')} | "
            f"{_g(r['h2'], '.0f')} | {_g(r['plain_h2'], '.0f')}, {_g(r['plain_max_db'], '.2f')} / "
            f"{_g(r['plain_max_deg'], '.2f')} |"
            for r in data["discretisation"]]
    blocks["discretisation"] = "\n".join([head, *rows])
    fr = data["friction"]
    flines = ["| case | predicted amplitude [V] | predicted period [s] | simulated amplitude [V] | simulated "
              "period [s] | slips | dead zone [rad] | gain scale |", "|---|---|---|---|---|---|---|---|"]
    for key, v in fr.items():
        p, s = v["predicted"], v["simulated"]
        if "remedy" in v:
            r = v["remedy"]
            flines.append(f"| {key} | {_g(p['amplitude_V'])} | {_g(p['period_s'], '.4g')} | {_g(s['amplitude_V'])} | "
                          f"{_g(s['period_s'], '.4g')} | {len(s['slips'])} | 0 | 1 |")
            flines.append(f"| {key}, remedy | none | - | - | - | {len(r['simulated_slips'])} | {_g(r['dead_zone'])} | "
                          f"{_g(r['gain_scale'])} |")
        else:
            flines.append(f"| {key} | {_g(p['amplitude_V'])} | {_g(p['period_s'], '.4g')} | {_g(s['amplitude_V'])} | "
                          f"{_g(s['period_s'], '.4g')} | {len(s['slips'])} | {_g(v['dead_zone'])} | "
                          f"{_g(v['gain_scale'])} |")
    errs = [f"{k}: amplitude {100 * v['amplitude_error']:+.1f} %, period {100 * v['period_error']:+.1f} %"
            for k, v in fr.items() if "amplitude_error" in v]
    blocks["friction"] = "\n".join(flines) + "\n\nDescribing function vs simulation (hold): " + "; ".join(errs) + "."
    return blocks


def rewrite_doc(blocks: dict[str, str], path: Path = DOC) -> str:
    """docs/campaigns.md with every generated block replaced (returns the new text, writes it)."""
    text = path.read_text()
    for name, body in blocks.items():
        pat = re.compile(rf"(<!-- figures:{re.escape(name)} -->\n).*?(\n<!-- /figures:{re.escape(name)} -->)", re.S)
        if not pat.search(text):
            raise SystemExit(f"{path}: no block <!-- figures:{name} --> ... <!-- /figures:{name} -->")
        text = pat.sub(lambda m, b=body: m.group(1) + b + m.group(2), text)
    path.write_text(text)
    return text


def doc_blocks(path: Path = DOC) -> dict[str, str]:
    """The generated blocks currently in docs/campaigns.md."""
    text = path.read_text()
    return {m.group(1): m.group(2) for m in
            re.finditer(r"<!-- figures:([\w-]+) -->\n(.*?)\n<!-- /figures:\1 -->", text, re.S)}


def numbers(text: str) -> list[float]:
    """The numbers in a ``measured`` text (to compare two runs within a tolerance)."""
    return [float(x) for x in NUMBER.findall(text)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--render-only", action="store_true", help="re-render docs/campaigns.md from the JSON")
    args = ap.parse_args(argv)
    if args.render_only:
        data = json.loads(DATA.read_text())
    else:
        t0 = time.perf_counter()
        data = {"full": run_summaries(False, args.workers), "reduced": run_summaries(True, args.workers),
                "discretisation": discretisation_table(), "friction": friction_table()}
        DATA.write_text(json.dumps(data, indent=1, default=float) + "\n")
        print(f"figures computed in {time.perf_counter() - t0:.0f} s -> {DATA}")
    rewrite_doc(render_blocks(data))
    print(f"rewrote the generated blocks of {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
