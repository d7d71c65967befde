"""The variable-table keys beyond the scalar co-simulation basics (interfaces, derivative,
event_indicator, nominal, reinit, every FMI 3 type, Enumeration, Binary, dimensions, structural
parameters): validation messages, the generated files, and staleness of the built test models."""

from __future__ import annotations

import textwrap
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmus import codegen
from fmus.build import build_fmu
from fmus.errors import VariableTableError
from fmus.variable_table import parse_table
from fmu_harness import FMICallException, Slave
from generation_check import assert_matches_a_fresh_generation

TEST_MODELS_DIR = Path(__file__).resolve().parents[1] / "fmu_models"
TEST_MODELS = [("BouncingBall", 2), ("BouncingBall", 3), ("Stair", 2), ("Stair", 3), ("StateSpace", 3),
               ("AllTypes", 3), ("Cosine", 2), ("Cosine", 3), ("Gain", 2), ("Gain", 3),
               ("Threshold", 2), ("Threshold", 3)]

HEAD = textwrap.dedent('''
    [model]
    name = "M"
    version = "1.0"
''')
ME_HEAD = HEAD + 'interfaces = ["co-simulation", "model-exchange"]\n'


def var(name: str, vr: int, type_: str, causality: str, **keys: str) -> str:
    lines = ["", "[[variable]]", f'name = "{name}"', f"vr = {vr}", f'type = "{type_}"', f'causality = "{causality}"']
    lines += [f"{k} = {v}" for k, v in keys.items()]
    return "\n".join(lines) + "\n"


N = var("n", 1, "UInt64", "structuralParameter", start="2", max="4")
A = var("A", 2, "Float64", "parameter", dimensions='["n", 3]', start="[[1, 2, 3], [4, 5, 6]]")
X = var("x", 3, "Float64", "local", dimensions='["n"]')
DX = var("der(x)", 4, "Float64", "local", dimensions='["n"]', derivative='"x"')
Z = var("z", 5, "Float64", "local", event_indicator="true")


def error_of(text: str) -> str:
    with pytest.raises(VariableTableError) as info:
        parse_table(text, folder_name="M")
    return str(info.value)


def test_arrays_structural_parameters_and_states_generate() -> None:
    t = parse_table(ME_HEAD + N + A + X + DX + Z + var("x1", 6, "Float64", "output", start="0.0", reinit="true",
                                                       nominal="2.0") + var("der(x1)", 7, "Float64", "local",
                                                                            derivative='"x1"'), folder_name="M")
    assert t.by_name("A").start == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0) and t.capacity(t.by_name("A")) == 12
    assert [(s.name, d.name) for s, d in t.states()] == [("x", "der(x)"), ("x1", "der(x1)")]
    header = codegen.variables_header(t)
    assert "#define FLX_MODEL_EXCHANGE 1" in header and "#define FLX_HAS_ARRAYS 1" in header
    assert "#define U64_n 0" in header and "#define F_A 0" in header and "#define F_x 12" in header
    assert "#define F_der_x 16" in header and "#define CAP_A 12u" in header
    source = codegen.variables_table_source(t)
    assert "static const FlxDimension dims_A[] = {{UINT64_C(2), 0}, {UINT64_C(3), -1}};" in source
    assert "const size_t flx_n_states = 2;" in source and "2.0}," in source  # the nominal of x1
    xml = codegen.model_description_xml(t, 3, "{0}", ["a.c"])
    assert "<ModelExchange" in xml and "<CoSimulation" in xml
    assert '<Dimension valueReference="1"/>' in xml and '<Dimension start="3"/>' in xml
    assert 'name="der(x)" valueReference="4"' in xml and 'derivative="3"' in xml
    assert '<ContinuousStateDerivative valueReference="4"/>' in xml and '<EventIndicator valueReference="5"/>' in xml
    assert 'initial="exact"' in xml and 'reinit="true"' in xml and 'nominal="2.0"' in xml


def test_generated_model_exchange_xml_is_valid_for_fmpy(tmp_path) -> None:
    table = ME_HEAD + var("h", 1, "Float64", "output", start="1.0", reinit="true") + var(
        "der(h)", 2, "Float64", "local", derivative='"h"') + Z + var(
        "color", 6, "Enumeration", "parameter", start="2", enum='{1 = "red", 2 = "green"}', declared_type='"Color"')
    t = parse_table(table, folder_name="M")
    for fmi in (2, 3):
        files = codegen.generate(t, fmi, ["a.c"], tmp_path / f"fmi{fmi}")
        md = read_model_description(str(files["modelDescription.xml"]), validate=True,
                                    validate_model_structure=True)
        assert md.numberOfEventIndicators == 1 and md.numberOfContinuousStates == 1
        assert md.modelExchange.modelIdentifier == "M"
        color = next(v for v in md.modelVariables if v.name == "color")
        assert color.type == "Enumeration" and color.declaredType.name == "Color"
    text = (tmp_path / "fmi2" / "modelDescription.xml").read_text()
    assert 'completedIntegratorStepNotNeeded="true"' in text and '<SimpleType name="Color">' in text
    assert 'needsCompletedIntegratorStep="false"' in (tmp_path / "fmi3" / "modelDescription.xml").read_text()


@pytest.mark.parametrize("text, message", [
    (HEAD + var("A", 1, "Float64", "parameter", dimensions='["n"]', start="[1]"), "dimension 'n' names no variable"),
    (HEAD + var("k", 1, "UInt64", "parameter", start="2") + var("A", 2, "Float64", "parameter",
                                                                  dimensions='["k"]', start="[1, 2]"),
     'a dimension must name a variable with causality = "structuralParameter"'),
    (HEAD + N + var("A", 2, "Float64", "parameter", dimensions='["n"]', start="[1, 2, 3]"),
     "start has 3 values but the dimensions [2]"),
    (HEAD + var("n", 1, "UInt64", "structuralParameter", start="2"), "a structural parameter needs max"),
    (HEAD + var("n", 1, "Int32", "structuralParameter", start="2", max="3"), 'must be type = "UInt64"'),
    (HEAD + var("s", 1, "String", "parameter", dimensions="[2]", start='["a", "b"]'), "arrays of String"),
    (HEAD + var("A", 1, "Float64", "parameter", dimensions="[2]", start="1.0"), "start of an array must be a list"),
    (HEAD + var("A", 1, "Float64", "parameter", start="[1.0]"), "the variable has no dimensions"),
    (HEAD + N + X + DX, 'derivative needs [model] interfaces = [..., "model-exchange"]'),
    (HEAD + Z, "event_indicator = true needs [model] interfaces"),
    (ME_HEAD + var("dx", 1, "Float64", "local", derivative='"nope"'), "derivative = 'nope' names no variable"),
    (ME_HEAD + var("p", 1, "Float64", "parameter", start="1.0") + var("dp", 2, "Float64", "local",
                                                                      derivative='"p"'), "a state must be"),
    (ME_HEAD + var("y", 1, "Float64", "output", reinit="true"), "reinit = true is for continuous states"),
    (ME_HEAD + var("z", 1, "Int32", "local", event_indicator="true"), "needs a continuous Float64 local"),
    (HEAD + var("c", 1, "Enumeration", "parameter", start="1"), "an Enumeration needs its items"),
    (HEAD + var("c", 1, "Enumeration", "parameter", start="1", enum='{1 = "a"}', declared_type='"T"')
     + var("d", 2, "Enumeration", "parameter", start="1", enum='{1 = "b"}', declared_type='"T"'),
     "declared_type 'T' is also used by 'c'"),
    (HEAD + var("u", 1, "UInt64", "parameter", start="-1"), "does not fit in UInt64"),
    (HEAD + var("b", 1, "Binary", "parameter", start='"0011"', max_size="1"), "start is 2 bytes long"),
    (HEAD + var("b", 1, "Binary", "parameter", start='"zz"'), "is not hexadecimal"),
    (HEAD.replace('version = "1.0"', 'interfaces = ["scheduled-execution"]') + var("u", 1, "Float64", "input",
                                                                                   start="0.0"),
     "[model] interfaces = ['scheduled-execution']"),
    (HEAD + var("u", 1, "Float64", "input", start="0.0") + var("y", 2, "Float64", "output",
                                                              depends_on='["x"]'), "which is not an input of M"),
])
def test_table_errors_name_the_variable_and_the_fix(text: str, message: str) -> None:
    assert message in error_of(text)


def test_fmi2_generation_refuses_fmi3_features(tmp_path) -> None:
    t = parse_table(HEAD + N + A, folder_name="M")
    with pytest.raises(VariableTableError, match=r"M\.n: type UInt64 exists in FMI 3\.0 only \(and 1 more\)"):
        codegen.generate(t, 2, ["a.c"], tmp_path)
    t = parse_table(HEAD + var("v", 1, "Float64", "parameter", dimensions="[2]", start="[1, 2]"), folder_name="M")
    with pytest.raises(VariableTableError, match=r"M\.v: an array \(dimensions = \[2\]\) exists in FMI 3\.0 only"):
        codegen.generate(t, 2, ["a.c"], tmp_path)


@pytest.mark.parametrize("model, fmi", TEST_MODELS, ids=[f"{m}-fmi{v}" for m, v in TEST_MODELS])
def test_built_test_model_matches_a_fresh_generation(test_fmu, model: str, fmi: int, tmp_path) -> None:
    """Fails when a generated file of a built test model is stale with respect to its table."""
    assert_matches_a_fresh_generation(test_fmu(model, fmi), TEST_MODELS_DIR / model, fmi, tmp_path)


ENUM_TABLE = textwrap.dedent('''
    [model]
    name = "EnumProbe"
    version = "1.0"

    [[variable]]
    name = "speed"
    vr = 1
    type = "Enumeration"
    causality = "parameter"
    variability = "tunable"
    declared_type = "Speed"
    enum = {1 = "slow", 5 = "fast"}
    start = 5

    [[variable]]
    name = "speed_out"
    vr = 2
    type = "Enumeration"
    causality = "output"
    declared_type = "Speed"
    enum = {1 = "slow", 5 = "fast"}
    depends_on = []
''')
ENUM_MODEL = textwrap.dedent('''
    #include "model.h"
    static void outputs(ModelData *d) { d->enm[E_speed_out] = d->enm[E_speed]; }
    ModelStatus model_initialize(ModelInstance *inst) { outputs(flx_data(inst)); return MODEL_OK; }
    ModelStatus model_do_step(ModelInstance *inst, double h) { (void)h; outputs(flx_data(inst)); return MODEL_OK; }
    ModelStatus model_update_outputs(ModelInstance *inst) { outputs(flx_data(inst)); return MODEL_OK; }
    void model_free(ModelInstance *inst) { (void)inst; }
''')


@pytest.fixture(scope="module")
def enum_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    root = tmp_path_factory.mktemp("enum-models")
    (root / "EnumProbe").mkdir()
    (root / "EnumProbe" / "variables.toml").write_text(ENUM_TABLE)
    (root / "EnumProbe" / "model_state.h").write_text("typedef struct ModelState { int unused; } ModelState;\n")
    (root / "EnumProbe" / "model.c").write_text(ENUM_MODEL)
    out = tmp_path_factory.mktemp("enum-fmus")
    return {v: build_fmu("EnumProbe", v, out, models_dir=root) for v in (2, 3)}


@pytest.mark.parametrize("fmi", [2, 3])
def test_enumerations_use_integer_in_fmi2_and_int64_in_fmi3(enum_fmus: dict[int, Path], fmi: int) -> None:
    slave = Slave(enum_fmus[fmi], logging_on=True)
    try:
        slave.initialize()
        get, set_ = (slave.raw.getInt64, slave.raw.setInt64) if fmi == 3 else (slave.raw.getInteger,
                                                                                 slave.raw.setInteger)
        assert get([2]) == [5]
        set_([1], [1])  # tunable in Step mode
        assert get([2]) == [1]
        with pytest.raises(FMICallException):
            set_([1], [3])
        assert "EnumProbe.speed = 3 is not one of the allowed values: expected one of 1 (slow), 5 (fast)" in \
            slave.log_text()
    finally:
        slave.close()
    xml = zipfile.ZipFile(enum_fmus[fmi]).read("modelDescription.xml").decode()
    assert ('<Enumeration declaredType="Speed" start="5"/>' if fmi == 2 else 'declaredType="Speed"') in xml
