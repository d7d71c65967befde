"""Benchmark: our master against peer masters and the physical floor, on the same FMUs, one run.

The system: the 7-FMU open-loop 2-DOF robot (FlexLink2DOF, 2 MotorAmplifiers, 2 StrainGauges, 2
Encoders; 8 connections; 2 ms steps; 14 s), amplifier inputs 0.6 V / -0.3 V as start values (no
controller; at 0.1 V the robot stays stuck in friction and every signal is constant). Engines,
interleaved, ``--rounds`` rounds (median reported), per communication step:

* ``master``       `cosim.master.Master` with the C step kernel (default) and its recording;
* ``master-py``    the same with ``kernel=False`` (the Python path);
* ``ecospy``       ecos (``EcosSimulation.step(n)``, one call) and stepping it from Python;
* ``libcosimpy``   libcosim ``simulate_until`` (FMI 2 only: FMI 3 crashes it);
* ``simulate_fmu`` fmpy.simulate_fmu on the plant alone (one FMU, its own loop);
* ``c_floor``      an all-C loop generated here from the master's own schedule: it dlopens the
                   same FMU binaries and makes exactly the master's FMI calls, straight-line, with
                   nothing else (no recording): the physical floor.

Prints one line ``master/ecospy = X`` and one ``master/c_floor = Y`` per FMI version (targets
X <= 1.0, Y <= 2.0), with the table. Pin the process (``taskset -c 0 python bench/peers.py``) for
like-for-like figures: libcosim and ecos start worker threads.

Run: ``python bench/peers.py [--rounds 3] [--duration 14] [--fmi 2 3]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import fmpy

_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from cosim.builtin import builtin_system  # noqa: E402
from cosim.master import Master  # noqa: E402
from cosim.system import System  # noqa: E402

INPUTS = {"amp1.u": 0.6, "amp2.u": -0.3}


def open_loop_system(fmi: int, duration: float) -> System:
    """The built-in 2-DOF robot with its amplifier inputs as start values and no controller."""
    s = builtin_system("flexlink2dof", fmi=fmi)
    for ref, value in INPUTS.items():
        s.set_start(ref, value)
    s.commands.clear()
    s.measured.clear()
    s.settings.stop_time = duration
    return s


# -- our master ---------------------------------------------------------------------------------------
def run_master(system: System, kernel: bool) -> float:
    with Master(system, kernel=kernel, fmu_logging=False) as m:
        r = m.run()
    return float(r.metadata["us_per_step"])


# -- ecos ----------------------------------------------------------------------------------------------
class _QuietStdout:
    """ecos prints progress lines from C on file descriptor 1: send them to /dev/null meanwhile."""

    def __enter__(self) -> None:
        sys.stdout.flush()
        self.saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)

    def __exit__(self, *exc: object) -> None:
        os.dup2(self.saved, 1)
        os.close(self.saved)


def run_ecos(system: System, one_call: bool) -> float:
    with _QuietStdout():
        return _run_ecos(system, one_call)


def _run_ecos(system: System, one_call: bool) -> float:
    from ecospy import EcosSimulation, EcosSimulationStructure

    checked = system.check()
    h = system.settings.step_size
    n = int(round((system.settings.stop_time - system.settings.start_time) / h))
    structure = EcosSimulationStructure()
    for name, fmu in checked.files.items():
        structure.add_model(name, str(fmu.path))
    for c in system.connections:
        src, dst = c.source.replace(".", "::", 1), c.target.replace(".", "::", 1)
        structure.make_real_connection(src, dst)
    params = {f"{inst}::{var}": value for inst, starts in checked.starts.items() for var, value in starts.items()}
    structure.add_parameter_set("start", params)
    with EcosSimulation(structure=structure, step_size=h) as sim:
        sim.init(parameter_set="start")
        t0 = time.perf_counter()
        if one_call:
            sim.step(n)
        else:
            for _ in range(n):
                sim.step(1)
        wall = time.perf_counter() - t0
        sim.terminate()
    return 1e6 * wall / n


# -- libcosim --------------------------------------------------------------------------------------------
def run_libcosim(system: System) -> float:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    checked = system.check()
    h = system.settings.step_size
    n = int(round((system.settings.stop_time - system.settings.start_time) / h))
    ex = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    index = {name: ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu.path), instance_name=name))
             for name, fmu in checked.files.items()}
    for inst, starts in checked.starts.items():
        for var, value in starts.items():
            vr = checked.files[inst].variables[var].vr
            kind = checked.files[inst].variables[var].type
            if kind == "Boolean":
                ex.boolean_initial_value(index[inst], vr, bool(value))
            elif kind == "Int32":
                ex.integer_initial_value(index[inst], vr, int(value))
            else:
                ex.real_initial_value(index[inst], vr, float(value))
    for c in system.connections:
        (si, sv), (ti, tv) = c.source.split(".", 1), c.target.split(".", 1)
        ex.connect_real_variables(index[si], checked.files[si].variables[sv].vr,
                                  index[ti], checked.files[ti].variables[tv].vr)
    t0 = time.perf_counter()
    ex.simulate_until(target_time=int(round(n * h * 1e9)))
    return 1e6 * (time.perf_counter() - t0) / n


# -- fmpy.simulate_fmu (plant alone) -----------------------------------------------------------------------
def run_simulate_fmu(system: System) -> float:
    checked = system.check()
    plant = checked.files["plant"]
    h = system.settings.step_size
    n = int(round((system.settings.stop_time - system.settings.start_time) / h))
    t0 = time.perf_counter()
    fmpy.simulate_fmu(str(plant.path), stop_time=n * h, step_size=h, output_interval=h,
                      start_values=dict(checked.starts["plant"]), output=["phi1"])
    return 1e6 * (time.perf_counter() - t0) / n


# -- the all-C floor -----------------------------------------------------------------------------------------
_C_TYPES = {("Float64", 2): ("fmi2Real", "Real"), ("Int32", 2): ("fmi2Integer", "Integer"),
            ("Boolean", 2): ("fmi2Boolean", "Boolean"), ("Float64", 3): ("fmi3Float64", "Float64"),
            ("Int32", 3): ("fmi3Int32", "Int32"), ("Boolean", 3): ("fmi3Boolean", "Boolean")}


def floor_source(master: Master, n_steps: int) -> str:
    """C source of a program that makes the master's FMI calls (its schedule) in a straight line."""
    plan = master._schedule(True)
    inst_index = {name: i for i, name in enumerate(master.instances)}
    fmi = {name: inst.fmi for name, inst in master.instances.items()}
    lines = ['#define _POSIX_C_SOURCE 200809L', '#include <dlfcn.h>', '#include <stdio.h>', '#include <stdlib.h>', '#include <string.h>',
             '#include <time.h>', '#include "fmi2FunctionTypes.h"', '#include "fmi3FunctionTypes.h"',
             f'static double bus[{max(master.layout.size, 1)}];',
             'static void logger2(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, '
             'fmi2String m, ...) { (void)e; (void)n; (void)s; (void)c; (void)m; }',
             'static void logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) '
             '{ (void)e; (void)s; (void)c; (void)m; }',
             'static void *sym(void *lib, const char *name) { void *f = dlsym(lib, name); '
             'if (!f) { fprintf(stderr, "missing %s\\n", name); exit(2); } return f; }',
             'int main(void) {', '    struct timespec a, b;']
    for name, inst in master.instances.items():
        i = inst_index[name]
        ident = inst.file.identifier("co-simulation")
        platform = "linux64" if inst.fmi == 2 else "x86_64-linux"
        so = Path(inst.fmu.unzipDirectory) / "binaries" / platform / f"{ident}.so"
        res = "file://" + str(Path(inst.fmu.unzipDirectory) / "resources")
        lines.append(f'    void *lib{i} = dlopen("{so}", RTLD_NOW | RTLD_LOCAL);')
        lines.append(f'    if (!lib{i}) {{ fprintf(stderr, "%s\\n", dlerror()); return 2; }}')
        md = inst.file.model_description
        t0, t1 = master.settings.start_time, master.settings.stop_time
        if inst.fmi == 2:
            lines += [
                f'    fmi2CallbackFunctions cb{i} = {{logger2, calloc, free, NULL, NULL}};',
                f'    fmi2Component c{i} = ((fmi2InstantiateTYPE *)sym(lib{i}, "fmi2Instantiate"))("{name}", '
                f'fmi2CoSimulation, "{md.guid}", "{res}", &cb{i}, fmi2False, fmi2False);',
                f'    ((fmi2SetupExperimentTYPE *)sym(lib{i}, "fmi2SetupExperiment"))(c{i}, fmi2False, 0.0, {t0!r}, '
                f'fmi2True, {t1!r});',
            ]
        else:
            lines.append(
                f'    fmi3Instance c{i} = ((fmi3InstantiateCoSimulationTYPE *)sym(lib{i}, "fmi3InstantiateCoSimulation"))'
                f'("{name}", "{md.instantiationToken}", "{res[7:]}/", fmi3False, fmi3False, fmi3False, fmi3False, '
                f'NULL, 0, NULL, logger3, NULL);')
        for var, value in master.checked.starts.get(name, {}).items():
            v = inst.file.variables[var]
            ctype, access = _C_TYPES[(v.type, inst.fmi)]
            literal = repr(float(value)) if v.type == "Float64" else str(int(value))
            extra = "" if inst.fmi == 2 else ", 1"
            lines.append(f'    {{ const fmi{inst.fmi}ValueReference r = {v.vr}u; const {ctype} x = {literal}; '
                         f'((fmi{inst.fmi}Set{access}TYPE *)sym(lib{i}, "fmi{inst.fmi}Set{access}"))(c{i}, &r, 1, &x{extra}); }}')
        if inst.fmi == 2:
            lines += [f'    ((fmi2EnterInitializationModeTYPE *)sym(lib{i}, "fmi2EnterInitializationMode"))(c{i});',
                      f'    ((fmi2ExitInitializationModeTYPE *)sym(lib{i}, "fmi2ExitInitializationMode"))(c{i});']
        else:
            lines += [f'    ((fmi3EnterInitializationModeTYPE *)sym(lib{i}, "fmi3EnterInitializationMode"))(c{i}, fmi3False, 0.0, '
                      f'{t0!r}, fmi3True, {t1!r});',
                      f'    ((fmi3ExitInitializationModeTYPE *)sym(lib{i}, "fmi3ExitInitializationMode"))(c{i});']
    # the function pointers and buffers of every call of the schedule
    calls: dict[str, list[str]] = {}
    decl: list[str] = []
    counter = [0]

    def emit(f) -> str:
        spec = f.spec
        j = counter[0]
        counter[0] += 1
        i = inst_index[spec.instance]
        v = fmi[spec.instance]
        if spec.kind == "dostep":
            hh = repr(spec.step)
            if v == 2:
                decl.append(f'    fmi2DoStepTYPE *f{j} = (fmi2DoStepTYPE *)sym(lib{i}, "fmi2DoStep");')
                return f'f{j}(c{i}, t, {hh}, fmi2True);'
            decl.append(f'    fmi3DoStepTYPE *f{j} = (fmi3DoStepTYPE *)sym(lib{i}, "fmi3DoStep");')
            return (f'{{ fmi3Boolean e, q, r; fmi3Float64 l; f{j}(c{i}, t, {hh}, fmi3True, &e, &q, &r, &l); }}')
        ctype, access = _C_TYPES[(spec.vtype, v)]
        direction = "Set" if spec.kind == "set" else "Get"
        vrs = ", ".join(f"{x}u" for x in spec.vrs)
        decl.append(f'    fmi{v}{direction}{access}TYPE *f{j} = (fmi{v}{direction}{access}TYPE *)'
                    f'sym(lib{i}, "fmi{v}{direction}{access}");')
        decl.append(f'    static const fmi{v}ValueReference v{j}[] = {{{vrs}}};')
        extra = "" if v == 2 else f", {spec.n_values}"
        n = spec.n_values
        if spec.kind == "set":
            decl.append(f'    static {ctype} b{j}[{n}];')
            copy = " ".join(f"b{j}[{k}] = ({ctype})bus[{s}];" for k, s in enumerate(spec.slots))
            return f'{copy} f{j}(c{i}, v{j}, {len(spec.vrs)}, b{j}{extra});'
        if spec.vtype == "Float64":
            return f'f{j}(c{i}, v{j}, {len(spec.vrs)}, &bus[{spec.slots[0]}]{extra});'
        decl.append(f'    static {ctype} b{j}[{n}];')
        copy = " ".join(f"bus[{s}] = (double)b{j}[{k}];" for k, s in enumerate(spec.slots))
        return f'f{j}(c{i}, v{j}, {len(spec.vrs)}, b{j}{extra}); {copy}'

    for phase in ("first_before", "before", "step_ops"):
        calls[phase] = [emit(f) for f in getattr(plan, phase)]
    init_gets = [emit(g) for name in master.instances for g in master.getters[name]]
    h = master.settings.step_size
    lines += decl
    lines.append(f'    double t = {master.settings.start_time!r};')
    lines += [f'    {c}' for c in init_gets]
    lines.append('    clock_gettime(CLOCK_MONOTONIC, &a);')
    lines.append(f'    for (long k = 0; k <= {n_steps}; k++) {{')
    lines.append(f'        t = {master.settings.start_time!r} + (double)k * {h!r};')
    lines.append('        if (k == 0) {')
    lines += [f'            {c}' for c in calls["first_before"]]
    lines.append('        } else {')
    lines += [f'            {c}' for c in calls["before"]]
    lines.append('        }')
    lines.append(f'        if (k == {n_steps}) break;')
    lines += [f'        {c}' for c in calls["step_ops"]]
    lines.append('    }')
    lines.append('    clock_gettime(CLOCK_MONOTONIC, &b);')
    lines.append(f'    double us = ((double)(b.tv_sec - a.tv_sec) * 1e6 + (double)(b.tv_nsec - a.tv_nsec) * 1e-3) / {n_steps}.0;')
    slot = master.layout.slot["plant.phi1"]
    lines.append(f'    printf("%.6f %.17g\\n", us, bus[{slot}]);')
    lines.append('    return 0;')
    lines.append('}')
    return "\n".join(lines) + "\n"


class CFloor:
    """The generated all-C loop, compiled once per FMI version."""

    def __init__(self, system: System, work: Path) -> None:
        self.master = Master(system, kernel=True, fmu_logging=False)
        s = system.settings
        self.n = int(round((s.stop_time - s.start_time) / s.step_size))
        src = work / "floor.c"
        src.write_text(floor_source(self.master, self.n))
        self.exe = work / "floor"
        headers = Path(fmpy.__file__).resolve().parent / "c-code"
        cc = os.environ.get("CC") or shutil.which("cc") or "gcc"
        subprocess.run([cc, "-O2", "-std=c99", f"-I{headers}", str(src), "-o", str(self.exe), "-ldl"], check=True)
        ours = self.master.run()
        self.reference = float(ours["plant.phi1"][-1])

    def run(self) -> float:
        out = subprocess.run([str(self.exe)], capture_output=True, text=True, check=True).stdout.split()
        us, phi1 = float(out[0]), float(out[1])
        if phi1 != self.reference:
            raise SystemExit(f"the C floor computed phi1 = {phi1!r}, the master {self.reference!r}: not the same calls")
        return us

    def close(self) -> None:
        self.master.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=14.0)
    ap.add_argument("--fmi", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    args = ap.parse_args()
    for v in args.fmi:
        system = open_loop_system(v, args.duration)
        engines = {
            "master": lambda: run_master(system, True),
            "master-py": lambda: run_master(system, False),
            "ecospy": lambda: run_ecos(system, True),
            "ecospy-loop": lambda: run_ecos(system, False),
            "simulate_fmu": lambda: run_simulate_fmu(system),
        }
        if v == 2:
            engines["libcosimpy"] = lambda: run_libcosim(system)
        with tempfile.TemporaryDirectory(prefix="flexlink-peers-") as tmp:
            floor = CFloor(system, Path(tmp))
            engines["c_floor"] = floor.run
            figures: dict[str, list[float]] = {k: [] for k in engines}
            try:
                for _ in range(args.rounds):
                    for name, run in engines.items():
                        figures[name].append(run())
            finally:
                floor.close()
        med = {k: statistics.median(x) for k, x in figures.items()}
        print(f"FMI {v}: 7-FMU open-loop 2-DOF robot, 2 ms, {args.duration:g} s, median of {args.rounds} "
              "interleaved rounds (us per communication step)")
        for name, x in figures.items():
            print(f"  {name:14s} {med[name]:8.2f}   (rounds: {', '.join(f'{y:.2f}' for y in x)})")
        print(f"FMI {v}: master/ecospy = {med['master'] / med['ecospy']:.2f}   (target <= 1.0)")
        print(f"FMI {v}: master/c_floor = {med['master'] / med['c_floor']:.2f}   (target <= 2.0)")
    try:
        print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    except OSError:
        pass


if __name__ == "__main__":
    main()
