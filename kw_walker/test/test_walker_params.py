"""Parameters: Table 3.1 defaults, presets, YAML loading and validation."""
import math

import pytest

from kw_walker.params import PRESETS, ParameterError, WalkerParams, load_params, preset


def test_defaults_are_table_3_1():
    p = WalkerParams()
    assert (p.a1, p.b1, p.a2, p.b2) == (0.375, 0.125, 0.175, 0.325)
    assert (p.mH, p.mt, p.ms) == (0.5, 0.5, 0.05)
    assert p.L == pytest.approx(1.0) and p.ls == pytest.approx(0.5) and p.lt == pytest.approx(0.5)
    assert (p.g, p.slope) == (9.81, 0.0504)


def test_thesis_preset():
    p = preset("thesis")
    assert p.g == 9.8
    assert p.slope == pytest.approx(0.0503685, abs=1e-7)
    assert math.sin(p.slope) * 144 == pytest.approx(7.25)
    with pytest.raises(ParameterError, match="unknown preset"):
        preset("nope")


def _write(tmp_path, text):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    return f


GOOD = "a1: 0.375\nb1: 0.125\na2: 0.175\nb2: 0.325\nmH: 0.5\nmt: 0.5\nms: 0.05\ng: 9.81\nslope: 0.0504\n"


def test_yaml_round_trip(tmp_path):
    assert load_params(_write(tmp_path, GOOD)) == PRESETS["default"]


@pytest.mark.parametrize("text, field", [
    (GOOD + "extra: 1\n", "extra"),
    (GOOD.replace("ms: 0.05\n", ""), "ms"),
    (GOOD.replace("b2: 0.325", "b2: abc"), "b2"),
    (GOOD.replace("a1: 0.375", "a1: -0.1"), "a1"),
    (GOOD.replace("mt: 0.5", "mt: 0"), "mt"),
    (GOOD.replace("slope: 0.0504", "slope: 0.6"), "slope"),
    (GOOD.replace("slope: 0.0504", "slope: 0"), "slope"),
    (GOOD.replace("g: 9.81", "g: true"), "g"),
])
def test_yaml_errors_name_file_and_field(tmp_path, text, field):
    f = _write(tmp_path, text)
    with pytest.raises(ParameterError) as e:
        load_params(f)
    assert str(f) in str(e.value) and field in str(e.value)


def test_yaml_syntax_error_names_line(tmp_path):
    f = _write(tmp_path, "a1: [0.3\nb1: 2\n")
    with pytest.raises(ParameterError, match="line"):
        load_params(f)


def test_compass_allows_zero_shank_mass(tmp_path):
    f = _write(tmp_path, GOOD.replace("ms: 0.05", "ms: 0"))
    with pytest.raises(ParameterError, match="ms"):
        load_params(f)
    assert load_params(f, model="compass").ms == 0.0
    with pytest.raises(ParameterError, match="swing leg"):
        WalkerParams(mt=0.0, ms=0.0).validated(model="compass")
