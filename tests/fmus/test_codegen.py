"""Variable-table validation and the generated files (fmus.variable_table, fmus.codegen)."""

from __future__ import annotations

import re
import textwrap

import pytest
from fmpy import read_model_description

from fmus import codegen
from fmus.build import discover_models, model_dir
from fmus.errors import FmuError, VariableTableError
from fmus.variable_table import format_number, load_table, parse_table

HEAD = textwrap.dedent('''
    [model]
    name = "M"
    description = "test"
    version = "1.0"
''')

U = '''
[[variable]]
name = "u"
vr = 1
type = "Float64"
causality = "input"
unit = "N.m"
start = 0.0
'''

Y = '''
[[variable]]
name = "y"
vr = 2
type = "Float64"
causality = "output"
depends_on = ["u"]
'''


def table(*variables: str, head: str = HEAD):
    return parse_table(head + "".join(variables), folder_name="M")


def error_of(*variables: str, head: str = HEAD) -> str:
    with pytest.raises(VariableTableError) as info:
        table(*variables, head=head)
    assert isinstance(info.value, FmuError) and isinstance(info.value, ValueError)
    return str(info.value)


def test_a_valid_table_parses_sorted_by_value_reference() -> None:
    t = table(Y, U)
    assert [v.name for v in t.variables] == ["u", "y"]
    assert t.by_name("y").depends_on == ("u",)
    assert t.by_name("u").variability == "continuous"


def test_duplicate_value_reference() -> None:
    message = error_of(U, Y.replace("vr = 2", "vr = 1"))
    assert "M.y" in message and "value reference 1 is already used by 'u'" in message


def test_duplicate_name() -> None:
    message = error_of(U, U.replace("vr = 1", "vr = 3"))
    assert "M.u" in message and "used twice" in message


def test_clashing_c_names() -> None:
    a = U.replace('name = "u"', 'name = "a.b"')
    b = U.replace('name = "u"', 'name = "a_b"').replace("vr = 1", "vr = 5")
    assert "clashes" in error_of(a, b)


def test_unknown_unit_names_the_fix() -> None:
    message = error_of(U.replace('"N.m"', '"furlong"'))
    assert "M.u" in message and "unknown unit 'furlong'" in message and "fmus/units.toml" in message


def test_start_out_of_range() -> None:
    p = '''
[[variable]]
name = "kappa"
vr = 3
type = "Float64"
causality = "parameter"
start = -1.0
min = 0.0
min_exclusive = true
max = 1e6
'''
    message = error_of(p)
    assert "M.kappa: start = -1.0 is out of range: expected 0 < kappa <= 1e6" in message


def test_depends_on_unknown_input() -> None:
    message = error_of(U, Y.replace('["u"]', '["tau9"]'))
    assert "M.y" in message and "'tau9', which is not an input" in message and "['u']" in message


def test_depends_on_only_for_outputs() -> None:
    assert "depends_on is for outputs only" in error_of(U.replace('start = 0.0', 'start = 0.0\ndepends_on = []'))


def test_missing_start_for_parameter_and_input() -> None:
    assert "a input needs a start value" in error_of(U.replace("start = 0.0\n", ""))


def test_unknown_key_is_a_typo() -> None:
    assert "unknown keys ['causalty']" in error_of(U.replace("causality", "causalty"))


def test_model_name_must_match_folder() -> None:
    with pytest.raises(VariableTableError, match="differs from the folder name 'Other'"):
        parse_table(HEAD + U, folder_name="Other")


def test_bad_type_causality_variability_combinations() -> None:
    assert "expected one of Float64" in error_of(U.replace('"Float64"', '"Real"'))
    assert "cannot be continuous" in error_of(
        U.replace('"Float64"', '"Int32"').replace('unit = "N.m"\n', '').replace("0.0", "0")
        + 'variability = "continuous"\n')
    assert "only for parameters" in error_of(U + 'variability = "fixed"\n')


def test_enum_rules() -> None:
    e = '''
[[variable]]
name = "noise"
vr = 4
type = "Int32"
causality = "parameter"
start = 2
enum = {0 = "none", 1 = "white"}
'''
    assert "not one of the enum values [0, 1]" in error_of(e)
    ok = table(e.replace("start = 2", "start = 1"))
    assert ok.by_name("noise").range_text() == "one of 0 (none), 1 (white)"
    assert (ok.by_name("noise").min, ok.by_name("noise").max) == (0, 1)


def test_exclusive_needs_a_bound_and_ranges_must_be_nonempty() -> None:
    assert "min_exclusive = true needs min" in error_of(U + "min_exclusive = true\n")
    assert "empty range" in error_of(U + "min = 1.0\nmax = 0.0\n")


def test_non_finite_values_are_rejected() -> None:
    assert "finite number" in error_of(U.replace("start = 0.0", "start = nan"))


@pytest.mark.parametrize("x, text", [(1e6, "1e6"), (0.5686, "0.5686"), (-1.0, "-1"), (2.5e-7, "2.5e-7"),
                                     (1500000.0, "1.5e6"), (100, "100"), (0.0, "0")])
def test_format_number(x: float, text: str) -> None:
    assert format_number(x) == text


def test_token_is_deterministic_and_content_dependent() -> None:
    a, b = table(U, Y), table(U, Y)
    assert codegen.instantiation_token(a) == codegen.instantiation_token(b)
    assert re.fullmatch(r"\{[0-9a-f-]{36}\}", codegen.instantiation_token(a))
    changed = table(U.replace("start = 0.0", "start = 1.0"), Y)
    assert codegen.instantiation_token(changed) != codegen.instantiation_token(a)


def test_header_defines_indices_and_value_references() -> None:
    p = U.replace('name = "u"', 'name = "motor.J"').replace("input", "parameter").replace("vr = 1", "vr = 7")
    header = codegen.variables_header(table(U, Y, p))
    assert "#define MODEL_IDENTIFIER M\n" in header
    assert '#define MODEL_NAME "M"' in header
    assert "#define N_FLOAT64 3" in header and "#define N_INT32 0" in header
    assert "#define F_u 0" in header and "#define F_y 1" in header and "#define F_motor_J 2" in header
    assert "#define VR_motor_J 7u" in header


def test_generated_xml_is_read_by_fmpy(tmp_path) -> None:
    t = table(U, Y)
    for fmi in (2, 3):
        files = codegen.generate(t, fmi, ["instance.c"], tmp_path / f"fmi{fmi}")
        md = read_model_description(str(files["modelDescription.xml"]), validate=True)
        outputs = [u.variable.name for u in md.outputs]
        assert outputs == ["y"]
        deps = [d.name for d in md.outputs[0].dependencies]
        assert deps == ["u"]
        assert md.guid == codegen.instantiation_token(t)
        units = {u.name: u.baseUnit for u in md.unitDefinitions}
        assert units["N.m"].kg == 1 and units["N.m"].m == 2 and units["N.m"].s == -2


@pytest.mark.parametrize("model", discover_models())
def test_every_model_table_is_valid(model: str) -> None:
    t = load_table(model_dir(model) / "variables.toml")
    assert t.name == model
    assert [v.vr for v in t.variables] == sorted(v.vr for v in t.variables)
