"""Mutation testing: apply each curated mutation to a copy of the tree and run the tests meant to kill it.

The mutations live in ``tools/mutations/<area>.toml``, one file per area so that whoever owns an area
owns its list (one ``[[mutation]]`` table each: ``id``, ``area`` -- defaults to the file's name --,
``file``, ``find`` -- text that must occur exactly once in the file --, ``replace``, ``tests`` --
the pytest arguments that should fail on the mutant --, ``why`` -- the regression it stands for --,
and, for a mutant that changes no behaviour, ``equivalent = "reason"``). A mutant is *killed* when
its tests fail (or time out), *survives* when they pass: a survivor is a regression the tests do
not see, i.e. a missing test. Equivalent mutants are listed, not counted.

The tree is copied once (the files git tracks plus untracked, non-ignored ones: the working tree as
it is); each mutant edits its copy, runs ``python -m pytest -x -q <tests>`` there, and is undone.
FMU and kernel caches are keyed by source fingerprints, so a mutated C file is rebuilt in the copy
and never pollutes the real caches' entries. Before the mutants, every distinct test selection runs
once on the unmutated copy: a selection that fails there is reported and its mutants skipped.

Usage::

    python tools/mutants.py                      # every area
    python tools/mutants.py --area cosim fmus    # some areas
    python tools/mutants.py --only cosim-nan-check --verbose
    python tools/mutants.py --list               # the mutations, no run

It prints, per area, ``killed / counted (rate)`` and every survivor; exit status 1 when an area is
below ``--target`` (default 0.95). It takes long (minutes per mutant on 2 cores): not part of CI.
See CONTRIBUTING.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTATIONS = Path(__file__).resolve().parent / "mutations"
AREAS = ("fmus", "cosim", "controller", "hil", "campaigns")


@dataclass
class Mutation:
    """One curated mutation (see the module docstring)."""

    id: str
    area: str
    file: str
    find: str
    replace: str
    tests: list[str]
    why: str
    equivalent: str = ""
    outcome: str = ""
    seconds: float = 0.0
    detail: str = field(default="", repr=False)


def load(folder: Path = MUTATIONS) -> list[Mutation]:
    """The mutations of every ``folder/*.toml``, checked (unique ids, known areas, every field present)."""
    files = sorted(folder.glob("*.toml"))
    if not files:
        raise SystemExit(f"{folder}: no mutation files (*.toml) found")
    out: list[Mutation] = []
    seen: set[str] = set()
    for path in files:
        data = tomllib.loads(path.read_text())
        for i, raw in enumerate(data.get("mutation", []), 1):
            raw = {"area": path.stem, **raw}
            missing = [k for k in ("id", "file", "find", "replace", "tests", "why") if k not in raw]
            if missing:
                raise SystemExit(f"{path}: mutation #{i} lacks {', '.join(missing)}")
            unknown = sorted(set(raw) - {"id", "area", "file", "find", "replace", "tests", "why", "equivalent"})
            if unknown:
                raise SystemExit(f"{path}: mutation {raw['id']!r}: unknown key(s) {unknown}")
            if raw["id"] in seen:
                raise SystemExit(f"{path}: mutation id {raw['id']!r} is used twice")
            if raw["area"] not in AREAS:
                raise SystemExit(f"{path}: mutation {raw['id']!r}: area {raw['area']!r} is not one of {AREAS}")
            seen.add(raw["id"])
            tests = raw["tests"] if isinstance(raw["tests"], list) else [raw["tests"]]
            out.append(Mutation(raw["id"], raw["area"], raw["file"], raw["find"], raw["replace"], tests,
                                raw["why"], raw.get("equivalent", "")))
    return out


def copy_tree(dst: Path) -> None:
    """Copy the working tree (tracked + untracked, not ignored) to ``dst``."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if not src.is_file():
            continue
        target = dst / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)


def run_tests(tree: Path, tests: list[str], timeout: float) -> tuple[bool, str]:
    """(passed, tail of the output) of ``pytest -x -q tests`` in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1",
               FLEXLINK_CACHE_DIR=str(tree.parent / "cache"))  # mutated C builds stay out of the real caches
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:g} s"
    return proc.returncode == 0, (proc.stdout + proc.stderr)[-1500:]


def apply(tree: Path, m: Mutation) -> str:
    """Apply ``m`` in ``tree``; return the original text of the file."""
    path = tree / m.file
    text = path.read_text()
    count = text.count(m.find)
    if count != 1:
        raise ValueError(f"'find' occurs {count} times in {m.file} (it must occur exactly once)")
    path.write_text(text.replace(m.find, m.replace, 1))
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--area", nargs="+", choices=AREAS, help="only these areas")
    ap.add_argument("--only", nargs="+", metavar="ID", help="only these mutation ids")
    ap.add_argument("--list", action="store_true", help="list the mutations and stop")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per test run (a timeout kills)")
    ap.add_argument("--target", type=float, default=0.95, help="kill rate each area must reach")
    ap.add_argument("--verbose", action="store_true", help="print the test output of every mutant")
    args = ap.parse_args()
    mutations = [m for m in load() if (not args.area or m.area in args.area) and (not args.only or m.id in args.only)]
    if args.list:
        for m in mutations:
            tag = f" (equivalent: {m.equivalent})" if m.equivalent else ""
            print(f"{m.area:10s} {m.id:40s} {m.file}: {m.why}{tag}")
        return 0
    with tempfile.TemporaryDirectory(prefix="flexlink-mutants-") as tmp:
        tree = Path(tmp) / "tree"
        copy_tree(tree)
        baseline: dict[tuple[str, ...], bool] = {}
        for m in mutations:
            key = tuple(m.tests)
            if key not in baseline:
                ok, tail = run_tests(tree, m.tests, args.timeout)
                baseline[key] = ok
                if not ok:
                    print(f"baseline FAILS for {' '.join(m.tests)}: its mutants are skipped\n{tail}", flush=True)
            if not baseline[key]:
                m.outcome = "skipped (baseline fails)"
                continue
            try:
                original = apply(tree, m)
            except ValueError as exc:
                m.outcome = f"stale ({exc})"
                print(f"{m.id}: {m.outcome}", flush=True)
                continue
            t0 = time.monotonic()
            try:
                passed, tail = run_tests(tree, m.tests, args.timeout)
            finally:
                (tree / m.file).write_text(original)
            m.seconds = time.monotonic() - t0
            m.outcome = "SURVIVED" if passed else "killed"
            m.detail = tail
            label = f"{m.outcome} (equivalent: {m.equivalent})" if m.equivalent else m.outcome
            print(f"{m.area:10s} {m.id:40s} {label:10s} {m.seconds:6.1f} s", flush=True)
            if args.verbose:
                print(tail)
    return report(mutations, args.target)


def report(mutations: list[Mutation], target: float) -> int:
    """Print the kill rate per area and the survivors; 1 when an area is below ``target``."""
    status = 0
    print("\narea        killed / counted   rate    (equivalent, stale, skipped)")
    for area in AREAS:
        ms = [m for m in mutations if m.area == area]
        if not ms:
            continue
        counted = [m for m in ms if not m.equivalent and m.outcome in ("killed", "SURVIVED")]
        killed = [m for m in counted if m.outcome == "killed"]
        other = [m for m in ms if m not in counted]
        rate = len(killed) / len(counted) if counted else 1.0
        print(f"{area:10s} {len(killed):6d} / {len(counted):<7d}   {100 * rate:5.1f} %  "
              f"({sum(1 for m in ms if m.equivalent)}, {sum(1 for m in other if m.outcome.startswith('stale'))}, "
              f"{sum(1 for m in other if m.outcome.startswith('skipped'))})")
        if rate < target:
            status = 1
    survivors = [m for m in mutations if m.outcome == "SURVIVED" and not m.equivalent]
    if survivors:
        print("\nsurvivors (regressions the tests do not see):")
        for m in survivors:
            print(f"  {m.id} ({m.file}): {m.why}")
    equivalents = [m for m in mutations if m.equivalent]
    if equivalents:
        print("\nequivalent mutants (no behaviour change; not counted):")
        for m in equivalents:
            print(f"  {m.id}: {m.equivalent} [{m.outcome}]")
    stale = [m for m in mutations if m.outcome.startswith("stale")]
    for m in stale:
        print(f"stale: {m.id}: {m.outcome} -- update tools/mutations/{m.area}.toml")
    return status


if __name__ == "__main__":
    sys.exit(main())
