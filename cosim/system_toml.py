"""Load and write systems in the TOML format documented in ``docs/systems.md``.

Every error names the file, the table and the key, and says what is allowed; `load_system` also
runs `System.check` unless ``check=False``, so unknown variables, type and unit mismatches and
algebraic loops are reported before anything runs.
"""

from __future__ import annotations

import difflib
import logging
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from cosim.errors import SystemDefinitionError
from cosim.system import COMPONENT_OPTIONS, System

logger = logging.getLogger(__name__)

_TOP = {"system", "fmus", "connections", "controller", "recording"}
_SYSTEM = {"name", "description", "step_size", "stop_time", "start_time", "algorithm", "order", "loops",
           "loop_tolerance", "nan"}
_FMU = {"fmu", "fmi", "start", *COMPONENT_OPTIONS}
_CONNECTION = {"from", "to"}
_CONTROLLER = {"measured", "commands", "law", "params"}
_RECORDING = {"variables", "every"}


def _unknown(where: str, got: dict[str, Any], allowed: set[str], source: str) -> None:
    extra = sorted(set(got) - allowed)
    if extra:
        hints = []
        for key in extra:
            close = difflib.get_close_matches(key, sorted(allowed), n=1, cutoff=0.6)
            if close:
                hints.append(f"{close[0]!r}" if len(extra) == 1 else f"{close[0]!r} for {key!r}")
        hint = f" (did you mean {', '.join(hints)}?)" if hints else ""
        raise SystemDefinitionError(
            f"{source}: unknown key{'s' if len(extra) > 1 else ''} {', '.join(map(repr, extra))} in "
            f"{where}{hint}; allowed: {', '.join(sorted(allowed))}"
        )


def _require(where: str, table: dict[str, Any], key: str, kind: type | tuple[type, ...], source: str) -> Any:
    if key not in table:
        raise SystemDefinitionError(f"{source}: {where} needs '{key}'")
    value = table[key]
    if isinstance(value, bool) and kind is not bool and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise SystemDefinitionError(f"{source}: {where}.{key} = {value!r} has the wrong type")
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise SystemDefinitionError(f"{source}: {where}.{key} = {value!r} must be a {names}")
    return value


def system_from_dict(data: dict[str, Any], base_dir: Path, source: str = "<dict>") -> System:
    """Build a `System` from parsed TOML data (no FMU is opened)."""
    _unknown("the top level", data, _TOP, source)
    head = data.get("system")
    if not isinstance(head, dict):
        raise SystemDefinitionError(f"{source}: missing [system] table (name, step_size, stop_time)")
    _unknown("[system]", head, _SYSTEM, source)
    name = _require("[system]", head, "name", str, source)
    step = float(_require("[system]", head, "step_size", (int, float), source))
    stop = float(_require("[system]", head, "stop_time", (int, float), source))
    start = float(_require("[system]", head, "start_time", (int, float), source)) if "start_time" in head else 0.0
    algorithm = head.get("algorithm", "gauss-seidel")
    order = head.get("order")
    rec = data.get("recording", {})
    if not isinstance(rec, dict):
        raise SystemDefinitionError(f"{source}: [recording] must be a table")
    _unknown("[recording]", rec, _RECORDING, source)
    every = rec.get("every", 1)
    if isinstance(every, bool) or not isinstance(every, int):
        raise SystemDefinitionError(f"{source}: recording.every = {every!r} must be an integer >= 1")
    loops = head.get("loops", "refuse")
    tolerance = head.get("loop_tolerance", 1e-10)
    system = System(name, step, stop, start, algorithm, order, every, base_dir=base_dir, loops=loops,
                    loop_tolerance=tolerance, nan=head.get("nan", "error"))
    system.description = str(head.get("description", ""))
    fmus = data.get("fmus")
    if not isinstance(fmus, dict) or not fmus:
        raise SystemDefinitionError(f"{source}: no [fmus.<instance>] tables; declare at least one FMU")
    for inst, table in fmus.items():
        where = f"[fmus.{inst}]"
        if not isinstance(table, dict):
            raise SystemDefinitionError(f"{source}: {where} must be a table with 'fmu = ...'")
        _unknown(where, table, _FMU, source)
        fmu = _require(where, table, "fmu", str, source)
        fmi = table.get("fmi")
        starts = table.get("start", {})
        if not isinstance(starts, dict):
            raise SystemDefinitionError(f"{source}: {where}.start must be a table of name = value")
        options = {k: table[k] for k in COMPONENT_OPTIONS if k in table}
        system.add_fmu(inst, fmu, start=_flatten(starts), fmi=fmi, **options)
    conns = data.get("connections", [])
    if not isinstance(conns, list):
        raise SystemDefinitionError(f"{source}: 'connections' must be an array of tables [[connections]]")
    for i, c in enumerate(conns):
        where = f"connection #{i + 1}"
        if isinstance(c, list) and len(c) == 2 and all(isinstance(x, str) for x in c):
            system.connect(c[0], c[1])
            continue
        if not isinstance(c, dict):
            raise SystemDefinitionError(f"{source}: {where} must be {{from = ..., to = ...}}")
        _unknown(where, c, _CONNECTION, source)
        system.connect(_require(where, c, "from", str, source), _require(where, c, "to", str, source))
    ctrl = data.get("controller", {})
    if not isinstance(ctrl, dict):
        raise SystemDefinitionError(f"{source}: [controller] must be a table")
    _unknown("[controller]", ctrl, _CONTROLLER, source)
    for key, add in (("measured", system.measure), ("commands", system.command)):
        table = ctrl.get(key, {})
        if not isinstance(table, dict):
            raise SystemDefinitionError(f"{source}: controller.{key} must be a table signal = 'instance.variable'")
        for sig, ref in table.items():
            if not isinstance(ref, str):
                raise SystemDefinitionError(f"{source}: controller.{key}.{sig} must be 'instance.variable'")
            add(sig, ref)
    law = ctrl.get("law")
    if law is not None and not isinstance(law, str):
        raise SystemDefinitionError(f"{source}: controller.law must be a control-law name such as \"foc\"")
    params = ctrl.get("params", {})
    if not isinstance(params, dict):
        raise SystemDefinitionError(f"{source}: [controller.params] must be a table of the law's settings "
                                    "(e.g. dead_zone = \"auto\")")
    system.default_law = law
    system.law_params = dict(params)
    variables = rec.get("variables", [])
    if not isinstance(variables, list) or not all(isinstance(v, str) for v in variables):
        raise SystemDefinitionError(f"{source}: recording.variables must be a list of 'instance.variable'")
    system.record(*variables)
    return system


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted variable names may be written as nested TOML tables (``damper.d = 1`` -> ``damper.d``)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def load_system(path: str | Path, check: bool = True) -> System:
    """Read a system TOML file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file; relative FMU paths in it are relative to its folder.
    check : bool
        Also run `System.check` (opens the FMUs, checks every connection) and raise on errors.

    Returns
    -------
    System
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SystemDefinitionError(f"system file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SystemDefinitionError(f"{path} is not valid TOML: {exc}") from exc
    system = system_from_dict(data, path.parent.resolve(), str(path))
    if check:
        system.check()
    return system


def system_to_dict(system: System) -> dict[str, Any]:
    """The TOML data of a system (inverse of `system_from_dict`)."""
    s = system.settings
    head: dict[str, Any] = {"name": system.name, "step_size": s.step_size, "stop_time": s.stop_time,
                            "start_time": s.start_time, "algorithm": s.algorithm}
    if system.description:
        head["description"] = system.description
    if s.order is not None:
        head["order"] = list(s.order)
    if s.loops != "refuse":
        head["loops"] = s.loops
        head["loop_tolerance"] = s.loop_tolerance
    if s.nan != "error":
        head["nan"] = s.nan
    fmus: dict[str, Any] = {}
    for c in system.components.values():
        t: dict[str, Any] = {"fmu": c.fmu}
        if c.fmi is not None:
            t["fmi"] = c.fmi
        t.update(c.options)
        if c.start:
            t["start"] = dict(c.start)
        fmus[c.name] = t
    data: dict[str, Any] = {"system": head, "fmus": fmus,
                            "connections": [{"from": c.source, "to": c.target} for c in system.connections]}
    ctrl: dict[str, Any] = {}
    if system.measured:
        ctrl["measured"] = dict(system.measured)
    if system.commands:
        ctrl["commands"] = dict(system.commands)
    if system.default_law:
        ctrl["law"] = system.default_law
    if system.law_params:
        ctrl["params"] = dict(system.law_params)
    if ctrl:
        data["controller"] = ctrl
    data["recording"] = {"variables": list(system.recorded), "every": s.record_every}
    return data


def dump_system(system: System, path: str | Path) -> Path:
    """Write a system as TOML (quoted keys keep dotted variable names flat)."""
    path = Path(path)
    path.write_text(tomli_w.dumps(system_to_dict(system)))
    return path
