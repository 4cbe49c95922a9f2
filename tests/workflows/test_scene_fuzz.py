"""Property-based: every scene field given an invalid value -> exit 2, the field named, and the
output directory neither created nor changed."""

import dataclasses
import math
import typing

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cornea_fenicsx.cli import main
from cornea_fenicsx.workflows.scene import Scene


def _leaf_fields(cls, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _leaf_fields(tp, f"{prefix}{f.name}.")
            continue
        args = typing.get_args(tp)
        if typing.get_origin(tp) is typing.Union and type(None) in args:  # Optional[X]: given, an X
            tp = next(a for a in args if a is not type(None))
        yield prefix + f.name, tp


FIELDS = sorted(_leaf_fields(Scene))
TOML_STRING = st.text(alphabet="abcxyz-_ ", max_size=8).map(lambda s: '"' + s + '"')
NUMBER = st.one_of(st.integers(-10**6, 10**6).map(str), st.floats(allow_nan=False, allow_infinity=False).map(repr))
NONFINITE = st.sampled_from(["nan", "inf", "-inf"])
ARRAY = st.just("[1, 2]")
BOOL = st.sampled_from(["true", "false"])
INVALID = {  # values that are the wrong type or non-finite for a field of this type
    float: st.one_of(TOML_STRING, NONFINITE, BOOL, ARRAY),
    int: st.one_of(TOML_STRING, BOOL, ARRAY, st.floats(0.1, 1e6).filter(lambda v: v != int(v)).map(repr)),
    str: st.one_of(NUMBER, BOOL, ARRAY),
    bool: st.one_of(NUMBER, TOML_STRING, ARRAY),
    tuple: st.one_of(TOML_STRING, NUMBER, st.just("[1, \"a\"]"), st.just("[nan]")),
    dict: st.one_of(NUMBER, TOML_STRING, BOOL),
}


def _toml_for(key, value):
    *section, name = key.split(".")
    return f"[{'.'.join(section)}]\n{name} = {value}\n"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_invalid_value_in_any_field(data, tmp_path, capsys):
    key, tp = data.draw(st.sampled_from(FIELDS))
    value = data.draw(INVALID[tp])
    scene = tmp_path / "fuzz.toml"
    scene.write_text(_toml_for(key, value))
    outdir = tmp_path / "out"
    assert main(["run", str(scene), "-o", str(outdir), "--quiet"]) == 2, (key, value)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], (key, value, err)
    assert not outdir.exists()


@pytest.mark.parametrize("key, tp", FIELDS)
def test_every_field_rejects_a_wrong_type(key, tp, tmp_path, capsys):
    wrong = {float: '"x"', int: "1.5", str: "3", bool: "1", tuple: '"x"', dict: "3"}[tp]
    scene = tmp_path / "s.toml"
    scene.write_text(_toml_for(key, wrong))
    existing = tmp_path / "out"
    existing.mkdir()
    (existing / "summary.json").write_text("old")
    assert main(["check", str(scene)]) == 2
    assert main(["run", str(scene), "-o", str(existing), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert all(key in line for line in err) and len(err) == 2
    assert (existing / "summary.json").read_text() == "old" and len(list(existing.iterdir())) == 1
