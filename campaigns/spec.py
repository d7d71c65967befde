"""Campaign specifications: the TOML format (``docs/campaigns.md``), the Python API, the expansion.

A campaign is a base scenario plus sweeps::

    [campaign]
    name = "offset-vs-noise"
    seed = 7            # master seed: random / Latin-hypercube samples and the derived noise seeds
    repeats = 3         # each point is run 3 times with derived noise seeds
    retries = 1         # a run that crashes its worker is retried at most this many times

    [base]              # parameters of every run (campaigns.parameters.PARAMETERS)
    robot = "2dof"
    controller = "foc"
    duration = 8.0

    [grid]              # full factorial over these lists
    controller = ["foc", "pd65"]
    offset = [0.0, 0.01, 0.02]

    [sample]            # n points drawn in these ranges ("random" or "lhs"), crossed with the grid
    method = "lhs"
    n = 10
    ranges = { noise_sigma = [0.0, 1e-3], m_t = [0.008, 0.012] }

The runs are grid x sample x repeats; swept values replace those of ``[base]``. Unless a run sets ``seed`` itself, repeat ``r`` gets the noise
seed `derive_seed` ``(master seed, r)`` -- the same for every point of a repeat (common random
numbers: differences between points are not blurred by different noise realisations).
Each run has an id: a hash of its parameters (`run_id`), the key of the results store.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import itertools
import json
import logging
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from campaigns.errors import CampaignSpecError
from campaigns.parameters import LAW_PREFIX, PARAMETERS, build_setup, check_value, derive_seed, lookup, suggest

logger = logging.getLogger(__name__)

CAMPAIGN_KEYS = ("name", "description", "seed", "repeats", "retries", "record", "system_hook", "summary",
                 "fmi", "controller_process", "timeout_s")
#: Largest campaign accepted without an explicit ``max_runs`` (``--max-runs``).
MAX_RUNS = 100_000
_MAX_RUNS: contextvars.ContextVar[int | None] = contextvars.ContextVar("flexlink_max_runs", default=None)
#: Default per-run wall-clock limit: `DEFAULT_TIMEOUT_BASE` + `DEFAULT_TIMEOUT_PER_SIMULATED_S` x duration [s].
DEFAULT_TIMEOUT_BASE = 60.0
DEFAULT_TIMEOUT_PER_SIMULATED_S = 10.0
#: Scenario keys a controller process cannot follow (it builds the registry's default trajectory).
TRAJECTORY_KEYS = ("phi1_target", "phi2_star", "theta_target", "move_start", "move_duration")
TOP_KEYS = ("campaign", "base", "grid", "sample", "reduced")
SAMPLE_KEYS = ("method", "n", "ranges")
SAMPLE_METHODS = ("random", "lhs")


@dataclass(frozen=True)
class Run:
    """One run of a campaign.

    Attributes
    ----------
    run_id : str
        16 hex digits of the sha256 of the canonical parameter JSON.
    index : int
        Position in the campaign (0-based).
    repeat : int
        Repeat index.
    params : dict
        Every parameter of the run (base, grid, sample, seed).
    """

    run_id: str
    index: int
    repeat: int
    params: dict[str, Any]


@dataclass
class CampaignSpec:
    """A campaign: base scenario, sweeps and options (see the module docstring).

    Parameters
    ----------
    name : str
        Campaign name (results folder metadata, reports).
    base : dict
        Parameters of every run; must contain ``robot``.
    grid : dict of str to list
        Full-factorial sweep.
    sample : dict
        ``{"method": "random"|"lhs", "n": int, "ranges": {key: [lo, hi]}}`` or empty.
    seed : int
        Master seed.
    repeats : int
        Runs per point.
    retries : int
        Attempts after a crashed or lost worker before the run is recorded as failed.
    record : bool, str or list of str
        What to store of each run's time series (`campaigns.series.RecordMode`: ``true`` = compact,
        ``"all"``, ``"decimated:N"``, a list of columns, ``false`` = ``"metrics-only"``).
    system_hook : str
        Optional ``"module:function"`` called as ``function(system, params)`` on each run's
        `cosim.system.System` before it is checked (add instruments, test FMUs ...).
    summary : str
        Name of the paper comparison written after the campaign (`campaigns.summaries`), or "".
    fmi : int
        FMI version of the built-in FMUs (2 or 3).
    controller_process : bool
        Run each law in its own controller process behind the lock-step link
        (`hil.lockstep.LockstepPort`) instead of in the worker; the law then follows the
        registry's default trajectory and its internal signals (``u_hat``) are not recorded.
    description : str
    timeout_s : float, optional
        Wall-clock limit of one run [s] (default: `default_timeout` of its duration); a run past it
        is stopped (killed if an FMU call does not return) and recorded with status ``timeout``.
    """

    name: str
    base: dict[str, Any]
    grid: dict[str, list[Any]] = field(default_factory=dict)
    sample: dict[str, Any] = field(default_factory=dict)
    seed: int = 1
    repeats: int = 1
    retries: int = 1
    record: Any = True
    system_hook: str = ""
    summary: str = ""
    fmi: int = 2
    controller_process: bool = False
    description: str = ""
    timeout_s: float | None = None

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "campaign", reduced: bool = False) -> "CampaignSpec":
        """Build and validate from the TOML structure (``[campaign]``, ``[base]``, ``[grid]``, ``[sample]``).

        With ``reduced=True`` the ``[reduced]`` table's ``base``/``grid``/``sample``/``campaign``
        entries replace those of the full campaign (the short form run in CI).
        """
        for key in data:
            if key not in TOP_KEYS:
                raise CampaignSpecError(f"{source}: unknown table [{key}]{suggest(key, TOP_KEYS)}; "
                                        f"allowed: {', '.join(TOP_KEYS)}")
        if reduced:
            red = data.get("reduced", {})
            for key in red:
                if key not in ("campaign", "base", "grid", "sample"):
                    raise CampaignSpecError(f"{source}: unknown table [reduced.{key}]; allowed: campaign, base, "
                                            "grid, sample")
            data = {k: dict(v) for k, v in data.items() if k != "reduced"}
            for key, table in red.items():
                if key == "sample":
                    data["sample"] = dict(table)
                else:
                    data.setdefault(key, {}).update(table)
        data = {k: v for k, v in data.items() if k != "reduced"}
        head = dict(data.get("campaign", {}))
        for key in head:
            if key not in CAMPAIGN_KEYS:
                raise CampaignSpecError(f"{source}: unknown key '{key}' in [campaign]{suggest(key, CAMPAIGN_KEYS)}; "
                                        f"allowed: {', '.join(CAMPAIGN_KEYS)}")
        if "name" not in head:
            raise CampaignSpecError(f"{source}: [campaign] needs a 'name'")
        spec = cls(name=str(head["name"]), base=dict(data.get("base", {})), grid=dict(data.get("grid", {})),
                   sample=dict(data.get("sample", {})), seed=head.get("seed", 1), repeats=head.get("repeats", 1),
                   retries=head.get("retries", 1), record=head.get("record", True),
                   system_hook=head.get("system_hook", ""), summary=head.get("summary", ""),
                   fmi=head.get("fmi", 2), controller_process=head.get("controller_process", False),
                   description=head.get("description", ""), timeout_s=head.get("timeout_s"))
        spec.validate(source)
        return spec

    @classmethod
    def load(cls, path: str | Path, reduced: bool = False) -> "CampaignSpec":
        """Read a campaign TOML file (``reduced``: apply its ``[reduced]`` table)."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as exc:
            raise CampaignSpecError(f"cannot read campaign file {path}: {exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise CampaignSpecError(f"{path}: invalid TOML ({exc})") from exc
        return cls.from_dict(data, source=str(path), reduced=reduced)

    def to_dict(self) -> dict[str, Any]:
        """The TOML structure (inverse of `from_dict`)."""
        head = {"name": self.name, "description": self.description, "seed": self.seed, "repeats": self.repeats,
                "retries": self.retries, "record": self.record, "system_hook": self.system_hook,
                "summary": self.summary, "fmi": self.fmi, "controller_process": self.controller_process}
        if self.timeout_s is not None:
            head["timeout_s"] = self.timeout_s
        out: dict[str, Any] = {"campaign": head, "base": dict(self.base)}
        if self.grid:
            out["grid"] = {k: list(v) for k, v in self.grid.items()}
        if self.sample:
            out["sample"] = dict(self.sample)
        return out

    # -- validation ------------------------------------------------------------------------------
    def validate(self, source: str = "campaign") -> None:
        """Check every key and value (before anything runs).

        Raises
        ------
        CampaignSpecError
            Naming the key, where it is, the allowed values and close matches for typos.
        """
        for key, value, kind in (("seed", self.seed, int), ("repeats", self.repeats, int),
                                 ("retries", self.retries, int), ("fmi", self.fmi, int),
                                 ("system_hook", self.system_hook, str),
                                 ("summary", self.summary, str),
                                 ("controller_process", self.controller_process, bool)):
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                raise CampaignSpecError(f"{source}: [campaign] {key} = {value!r} must be a {kind.__name__}")
        if self.repeats < 1 or self.retries < 0 or self.seed < 0 or self.fmi not in (2, 3):
            raise CampaignSpecError(f"{source}: [campaign] needs repeats >= 1, retries >= 0, seed >= 0 and "
                                    f"fmi = 2 or 3 (got {self.repeats}, {self.retries}, {self.seed}, {self.fmi})")
        if self.system_hook and ":" not in self.system_hook:
            raise CampaignSpecError(f"{source}: system_hook {self.system_hook!r} must be 'module:function'")
        from campaigns.series import RecordMode  # noqa: PLC0415

        RecordMode.parse(self.record, f"{source}: [campaign] record")
        if self.timeout_s is not None and (isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, (int, float))
                                           or not math.isfinite(self.timeout_s) or self.timeout_s <= 0):
            raise CampaignSpecError(f"{source}: [campaign] timeout_s = {self.timeout_s!r} must be a number of seconds > 0")
        robot = self.base.get("robot")
        if robot is None and "robot" not in self.grid:
            raise CampaignSpecError(f"{source}: [base] needs 'robot' (one of {', '.join(PARAMETERS['robot'].choices or ())})")
        if "robot" in self.grid or "robot" in self.sample.get("ranges", {}):
            raise CampaignSpecError(f"{source}: 'robot' cannot be swept; write one campaign per robot")
        for key, value in self.base.items():
            check_value(key, value, robot, f"{source} [base]")
        for key, values in self.grid.items():
            where = f"{source} [grid]"
            lookup(key, robot, where)
            if not isinstance(values, list) or not values:
                raise CampaignSpecError(f"{where}: '{key}' must be a non-empty list of values, got {values!r}")
            for v in values:
                check_value(key, v, robot, where)
            if len(set(map(repr, values))) != len(values):
                raise CampaignSpecError(f"{where}: '{key}' lists a value twice: {values!r}")
        if self.sample:
            self._validate_sample(source, robot)
        if self.controller_process:
            used = [k for k in TRAJECTORY_KEYS
                    if k in self.base or k in self.grid or k in self.sample.get("ranges", {})]
            if used:
                raise CampaignSpecError(
                    f"{source}: controller_process = true runs the law in its own process with the registry's "
                    f"default trajectory; remove {', '.join(used)} or set controller_process = false")
        self._check_size(source)
        if self.system_hook:
            from campaigns.run_one import resolve_hook  # noqa: PLC0415 (imports the hook's module)

            resolve_hook(self.system_hook, source)
        seen: set[tuple[str, Any]] = set()
        for run in self.iter_runs():   # full check of every run's parameter set (cheap, no FMU)
            build_setup(run.params)
            law = tuple(sorted((k, repr(v)) for k, v in run.params.items() if k.startswith(LAW_PREFIX)))
            key = (run.params.get("controller", ""), law, run.params.get("Ts"), run.params.get("p"))
            if key not in seen and len(seen) < 64:
                seen.add(key)
                _check_law(run.params, source)

    def count(self) -> int:
        """Number of runs (grid x sample x repeats), computed without expanding them."""
        n = math.prod(len(v) for v in self.grid.values()) if self.grid else 1
        if self.sample:
            n *= int(self.sample.get("n", 1))
        return n * int(self.repeats)

    def _check_size(self, source: str) -> None:
        limit = _MAX_RUNS.get()
        limit = MAX_RUNS if limit is None else limit
        n = self.count()
        if n > limit:
            parts = [f"{len(v)} {k}" for k, v in self.grid.items()]
            if self.sample:
                parts.append(f"{self.sample.get('n')} samples")
            parts.append(f"{self.repeats} repeats")
            raise CampaignSpecError(
                f"{source}: campaign '{self.name}' has {n:,} runs ({' x '.join(parts)}), more than the limit of "
                f"{limit:,}; shrink the sweep or allow it with --max-runs {n} (run_limit({n}) in Python)")

    def _validate_sample(self, source: str, robot: str | None) -> None:
        where = f"{source} [sample]"
        for key in self.sample:
            if key not in SAMPLE_KEYS:
                raise CampaignSpecError(f"{where}: unknown key '{key}'{suggest(key, SAMPLE_KEYS)}; allowed: "
                                        f"{', '.join(SAMPLE_KEYS)}")
        method = self.sample.get("method", "lhs")
        if method not in SAMPLE_METHODS:
            raise CampaignSpecError(f"{where}: method = {method!r}; use one of {', '.join(SAMPLE_METHODS)}")
        n = self.sample.get("n")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise CampaignSpecError(f"{where}: n = {n!r} must be an integer >= 1")
        ranges = self.sample.get("ranges")
        if not isinstance(ranges, dict) or not ranges:
            raise CampaignSpecError(f"{where}: 'ranges' must map parameters to [low, high]")
        for key, rng in ranges.items():
            par = lookup(key, robot, where)
            if par is not None and par.kind not in ("float", "int"):
                raise CampaignSpecError(f"{where}: '{key}' cannot be sampled (only numeric parameters)")
            if not (isinstance(rng, list) and len(rng) == 2):
                raise CampaignSpecError(f"{where}: range of '{key}' must be [low, high], got {rng!r}")
            if par is None:                       # law.* override: numbers, checked by make_law
                if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng):
                    raise CampaignSpecError(f"{where}: range of '{key}' must be two numbers, got {rng!r}")
                lo, hi = float(rng[0]), float(rng[1])
            else:
                lo, hi = (par.check(v, where) for v in rng)
            if not lo < hi:
                raise CampaignSpecError(f"{where}: range of '{key}' needs low < high, got {rng!r}")
            if key in self.grid:
                raise CampaignSpecError(f"{where}: '{key}' is also swept in [grid]; sweep it in one place")

    # -- expansion -------------------------------------------------------------------------------
    def sample_points(self) -> list[dict[str, Any]]:
        """The random / Latin-hypercube points (``[{}]`` without a sample), from the master seed."""
        return list(self.iter_sample_points())

    def _unit_samples(self) -> np.ndarray:
        """The sample in the unit cube, ``(n, number of ranges)`` (8 bytes per value)."""
        keys = list(self.sample["ranges"])
        n = int(self.sample["n"])
        rng = np.random.default_rng(self.seed)
        if self.sample.get("method", "lhs") == "lhs":
            u = np.empty((n, len(keys)))
            for j in range(len(keys)):
                u[:, j] = (rng.permutation(n) + rng.random(n)) / n
            return u
        return rng.random((n, len(keys)))

    def iter_sample_points(self, unit: np.ndarray | None = None) -> Iterator[dict[str, Any]]:
        """The points of `sample_points`, one at a time (``unit``: `_unit_samples`, if already drawn)."""
        if not self.sample:
            yield {}
            return
        ranges = self.sample["ranges"]
        keys = list(ranges)
        bounds = [tuple(float(v) for v in ranges[key]) for key in keys]
        ints = [key in PARAMETERS and PARAMETERS[key].kind == "int" for key in keys]
        u = self._unit_samples() if unit is None else unit
        for row in u:
            pt: dict[str, Any] = {}
            for key, (lo, hi), is_int, x in zip(keys, bounds, ints, row.tolist()):
                value = lo + (hi - lo) * x
                pt[key] = int(min(hi, np.floor(value))) if is_int else value
            yield pt

    def runs(self) -> list[Run]:
        """Every run of the campaign, in a stable order (grid x sample x repeats)."""
        return list(self.iter_runs())

    def iter_runs(self) -> Iterator[Run]:
        """The runs of `runs`, one at a time (a 100,000-run campaign is never held as a list)."""
        keys = list(self.grid)
        combos = itertools.product(*(self.grid[k] for k in keys)) if keys else iter([()])
        unit = self._unit_samples() if self.sample else None    # n x k floats, not n dicts
        ids: set[str] = set()
        index = 0
        for combo in combos:
            for pt in self.iter_sample_points(unit):
                for r in range(self.repeats):
                    params = dict(self.base)
                    params.update(zip(keys, combo))
                    params.update(pt)
                    if "seed" not in params:
                        params["seed"] = derive_seed(self.seed, r)
                    rid = run_id(params, r)
                    if rid in ids:
                        raise CampaignSpecError(
                            f"campaign '{self.name}': two runs have identical parameters {params}; with "
                            "repeats > 1 do not fix 'seed' in [base]")
                    ids.add(rid)
                    yield Run(rid, index, r, params)
                    index += 1

    def run_timeout(self, params: dict[str, Any]) -> float:
        """The wall-clock limit of a run with ``params`` [s]: ``timeout_s``, else `default_timeout`."""
        if self.timeout_s is not None:
            return float(self.timeout_s)
        duration = params.get("duration")
        return default_timeout(float(duration) if duration is not None else build_setup(params).duration)


def default_timeout(duration: float) -> float:
    """Default per-run wall-clock limit for ``duration`` simulated seconds [s]: generous (a run is
    normally 10-100x faster than real time), only there to end runs that hang."""
    return DEFAULT_TIMEOUT_BASE + DEFAULT_TIMEOUT_PER_SIMULATED_S * duration


@contextlib.contextmanager
def run_limit(max_runs: int | None) -> Iterator[None]:
    """Accept campaigns of up to ``max_runs`` runs inside the ``with`` block (default `MAX_RUNS`).

    >>> with run_limit(200_000):                          # doctest: +SKIP
    ...     spec = load_campaign("huge.toml")
    """
    token = _MAX_RUNS.set(max_runs)
    try:
        yield
    finally:
        _MAX_RUNS.reset(token)


def canonical_json(obj: Any) -> str:
    """Sorted, compact JSON with floats as ``repr`` (bit-exact identity of parameter sets)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def run_id(params: dict[str, Any], repeat: int) -> str:
    """16 hex digits identifying a parameter set (and repeat index)."""
    text = canonical_json({"params": params, "repeat": repeat})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_law(params: dict[str, Any], source: str) -> None:
    """Build the law once to check ``law.*`` overrides and design feasibility before any run."""
    from campaigns.run_one import make_run_law  # noqa: PLC0415 (imports controller)

    try:
        make_run_law(build_setup(params))
    except CampaignSpecError:
        raise
    except Exception as exc:
        laws = {k: v for k, v in params.items() if k.startswith(LAW_PREFIX)}
        raise CampaignSpecError(
            f"{source}: controller '{params.get('controller')}' with {laws or 'default parameters'}"
            f"{', p = ' + str(params['p']) if 'p' in params else ''} cannot be built: {exc}"
        ) from exc
