"""The "Probe" test model: a variable table that covers every type, bound kind and failure path
of the runtime, with its model code; written into a temporary models folder by the tests.

Imported by name (not through ``conftest``, which another test folder's conftest could shadow).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

PROBE_TABLE = textwrap.dedent('''
    [model]
    name = "Probe"
    description = "Runtime test model: every type, bound kind and failure path"
    version = "1.0"
    [model.default_experiment]
    start = 0.0
    stop = 2.0
    step = 0.01

    [[variable]]
    name = "p_pos"
    vr = 1
    type = "Float64"
    causality = "parameter"
    variability = "fixed"
    unit = "m"
    start = 1.0
    min = 0.0
    min_exclusive = true
    max = 1e6
    description = "Strictly positive length"

    [[variable]]
    name = "gain"
    vr = 2
    type = "Float64"
    causality = "parameter"
    variability = "tunable"
    start = 2.0
    min = -10.0
    max = 10.0

    [[variable]]
    name = "mode"
    vr = 3
    type = "Int32"
    causality = "parameter"
    variability = "fixed"
    start = 0
    enum = {0 = "off", 1 = "on", 3 = "turbo"}

    [[variable]]
    name = "count"
    vr = 4
    type = "Int32"
    causality = "parameter"
    variability = "tunable"
    start = 5
    min = 0
    max = 100

    [[variable]]
    name = "flag"
    vr = 5
    type = "Boolean"
    causality = "parameter"
    variability = "tunable"
    start = false

    [[variable]]
    name = "label"
    vr = 6
    type = "String"
    causality = "parameter"
    variability = "fixed"
    start = "probe"

    [[variable]]
    name = "u"
    vr = 10
    type = "Float64"
    causality = "input"
    start = 0.0

    [[variable]]
    name = "y"
    vr = 20
    type = "Float64"
    causality = "output"
    description = "gain * u (direct feedthrough)"
    depends_on = ["u"]

    [[variable]]
    name = "acc"
    vr = 21
    type = "Float64"
    causality = "output"
    description = "integral of u (a state)"
    depends_on = []

    [[variable]]
    name = "nsteps"
    vr = 22
    type = "Int32"
    causality = "output"
    variability = "discrete"
    depends_on = []

    [[variable]]
    name = "on"
    vr = 23
    type = "Boolean"
    causality = "output"
    variability = "discrete"
    depends_on = []
''')

PROBE_STATE = textwrap.dedent('''
    #ifndef PROBE_MODEL_STATE_H
    #define PROBE_MODEL_STATE_H
    typedef struct ModelState { double acc; int nsteps; } ModelState;
    #endif
''')

# u = 7 -> the model reports an error; u = 666 -> a fatal error; u = 13 -> the model (wrongly) produces NaN, which the
# runtime must catch. count > 50 with mode == 0 is a relation the table cannot express.
PROBE_MODEL = textwrap.dedent('''
    #include <math.h>
    #include "model.h"

    static void outputs(ModelData *d) {
        d->f64[F_y] = d->f64[F_gain] * d->f64[F_u];
        d->f64[F_acc] = d->state.acc;
        d->i32[I_nsteps] = d->state.nsteps;
        d->b[B_on] = d->b[B_flag];
    }

    ModelStatus model_initialize(ModelInstance *inst) {
        ModelData *d = flx_data(inst);
        if (d->i32[I_count] > 50 && d->i32[I_mode] == 0) {
            flx_log_error(inst, "Probe.count = %d needs Probe.mode != 0 (count > 50)", d->i32[I_count]);
            return MODEL_ERROR;
        }
        d->state.acc = 0.0;
        d->state.nsteps = 0;
        outputs(d);
        return MODEL_OK;
    }

    ModelStatus model_do_step(ModelInstance *inst, double h) {
        ModelData *d = flx_data(inst);
        if (d->f64[F_u] == 666.0) {
            flx_log_error(inst, "Probe: u = 666 is the test fatal input");
            return MODEL_FATAL;
        }
        if (d->f64[F_u] == 7.0) {
            flx_log_error(inst, "Probe: u = 7 is the test failure input");
            d->state.acc = NAN; /* must not leak: the runtime restores the data */
            return MODEL_ERROR;
        }
        d->state.acc += h * d->f64[F_u] * d->f64[F_p_pos];
        d->state.nsteps += 1;
        outputs(d);
        if (d->f64[F_u] == 13.0) {
            d->f64[F_acc] = NAN; /* a model bug: the runtime must catch it */
        }
        return MODEL_OK;
    }

    ModelStatus model_update_outputs(ModelInstance *inst) {
        outputs(flx_data(inst));
        return MODEL_OK;
    }

    void model_free(ModelInstance *inst) { (void)inst; }
''')


def write_probe_model(models_dir: Path, *, table: str = PROBE_TABLE, model_c: str = PROBE_MODEL) -> Path:
    """Write the probe model folder ``models_dir/Probe`` and return it."""
    folder = Path(models_dir) / "Probe"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "variables.toml").write_text(table)
    (folder / "model_state.h").write_text(PROBE_STATE)
    (folder / "model.c").write_text(model_c)
    return folder
