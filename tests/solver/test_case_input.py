"""Case files: defaults, overrides, round trips, and clear errors for bad input (exit 2, nothing written)."""

import json
import tomllib

import pytest

from solver.case import CaseError, build_case
from solver.library import builtin_names, case_to_toml, load_case
from tests.conftest import slosh

GOOD = """
name = "t"
dims = 2
[tank]
breadth = 1.0
height = 0.6
[water]
H = 0.3
[resolution]
H_over_dr = 10
[time]
t_end = 0.01
"""

MOTION_HEADER = "t,surge,sway,heave,roll,pitch,yaw\n"


def write_case(tmp_path, text, motion_csv=None):
    if motion_csv is not None:
        (tmp_path / "m.csv").write_text(motion_csv)
        text += '\n[motion]\nkind = "file"\npath = "m.csv"\n'
    p = tmp_path / "case.toml"
    p.write_text(text)
    return p


BAD = {
    "malformed": (GOOD.replace("dims = 2", "dims = = 2"), None, "malformed TOML"),
    "unknown-key": (GOOD.replace("[tank]", "[tank]\nwidth = 2.0"), None, "tank.width: Extra inputs are not permitted"),
    "negative-resolution": (GOOD.replace("H_over_dr = 10", "dr = -0.01"), None, "resolution.dr: Input should be greater than 0"),
    "fill-above-tank": (GOOD.replace("H = 0.3", "H = 0.9"), None, "water.H: fill height 0.9 m is above the tank"),
    "motion-missing-column": (GOOD, "t,surge,sway,heave,roll,pitch\n" + "".join(f"{t},0,0,0,0,0\n" for t in range(5)),
                              "motion.path: m.csv lacks the column(s) yaw"),
    "motion-non-monotonic": (GOOD, MOTION_HEADER + "0,0,0,0,0,0,0\n1,0,0,0,0,0,0\n0.5,0,0,0,0,0,0\n2,0,0,0,0,0,0\n3,0,0,0,0,0,0\n",
                             "motion.path: time is not strictly increasing at data row 3"),
    "motion-nan": (GOOD, MOTION_HEADER + "".join(f"{t},0,nan,0,0,0,0\n" for t in range(5)), "non-finite value in data row 1"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_is_a_clear_error_and_writes_nothing(tmp_path, name):
    text, motion, expected = BAD[name]
    case = write_case(tmp_path, text, motion)
    out = tmp_path / "out"
    r = slosh("run", str(case), "--out", str(out), "--quiet")
    assert r.returncode == 2, r.stderr
    assert expected in r.stderr
    assert not out.exists()


def test_set_overrides_and_unknown_override_key(tmp_path):
    case = load_case(str(write_case(tmp_path, GOOD)), ["time.t_end=0.5", "fluid.c0=33"])
    assert case.time.t_end == 0.5 and case.fluid.c0 == 33.0
    with pytest.raises(CaseError, match="fluid.speed: Extra inputs"):
        load_case(str(write_case(tmp_path, GOOD)), ["fluid.speed=3"])


def test_defaults_come_from_the_model():
    case = build_case({})
    assert case.fluid.Cs == 0.18 and case.resolution.cfl == 0.6 and case.resolution.kernel == "wendland-c2"


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_case_round_trips_through_show(name):
    case = load_case(name)
    again = build_case(tomllib.loads(case_to_toml(case)))
    assert again.case_hash() == case.case_hash()


def test_cli_cases_show_and_schema():
    r = slosh("cases")
    assert r.returncode == 0 and "dam-break-2d" in r.stdout
    r = slosh("case", "show", "sloshing-2d", "--set", "time.t_end=3")
    assert r.returncode == 0 and "t_end = 3" in r.stdout
    r = slosh("case", "schema")
    schema = json.loads(r.stdout)
    assert schema["additionalProperties"] is False and "resolution" in schema["properties"]


def test_extends_with_another_kind_replaces_the_table():
    from solver.library import deep_merge

    base = {"motion": {"kind": "harmonic", "dof": "sway", "amplitude": 0.03}, "tank": {"kind": "box", "length": 1.0}}
    out = deep_merge(base, {"motion": {"kind": "file", "path": "m.csv"}, "tank": {"length": 2.0}})
    assert out["motion"] == {"kind": "file", "path": "m.csv"}  # not a file motion with harmonic leftovers
    assert out["tank"] == {"kind": "box", "length": 2.0}  # same (or unnamed) kind: merged key by key
