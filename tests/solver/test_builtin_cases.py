"""Every built-in case runs the validated scheme; the full ones at a validated resolution (issue 13).

The scheme fields (kernel, h/dr, Riemann solver, limiter, wall, shifting, collisions and their parting, balance,
consistency) are left to the per-dims
defaults of ``solver.names.SCHEME_DEFAULTS`` and the ``Resolution`` model, so a change of the
validated scheme reaches every case; a full case (not ``-quick``) runs at or above the H/dr at
which the validation suite states its criteria (``solver.validation.VALIDATED_H_OVER_DR``).
"""

import pytest

from solver.case import Resolution
from solver.library import builtin_names, load_case, read_case_data
from solver.names import SCHEME_DEFAULTS
from solver.validation import VALIDATED_H_OVER_DR

SCHEME_FIELDS = ("kernel", "h_over_dr", "riemann", "limiter", "wall", "shifting", "collisions", "collisions_part", "balance",
                 "consistency")


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_case_runs_the_default_scheme(name):
    data, _ = read_case_data(name)  # the whole `extends` chain, merged
    pinned = sorted(set(SCHEME_FIELDS) & set(data.get("resolution", {})))
    assert not pinned, f"{name} pins {pinned}: built-in cases take the validated per-dims scheme"
    case = load_case(name)
    defaults = {**{f: Resolution.model_fields[f].default for f in SCHEME_FIELDS}, **SCHEME_DEFAULTS[case.dims]}
    assert {f: getattr(case.resolution, f) for f in SCHEME_FIELDS} == defaults


@pytest.mark.parametrize("name", [n for n in builtin_names() if not n.endswith("-quick")])
def test_full_builtin_case_is_at_a_validated_resolution(name):
    case = load_case(name)
    h_over_dr = case.water_depth / case.dr
    assert h_over_dr >= VALIDATED_H_OVER_DR[case.dims], (
        f"{name}: H/dr {h_over_dr:g} is below the {case.dims}D validated {VALIDATED_H_OVER_DR[case.dims]}")


def test_quick_cases_say_they_are_plumbing():
    for name in (n for n in builtin_names() if n.endswith("-quick")):
        assert "plumbing" in load_case(name).description, name


def demo_case() -> str:
    """The case `make demo` submits, read from the Makefile (so the test follows the demo)."""
    import re
    from pathlib import Path

    make = (Path(__file__).parents[2] / "Makefile").read_text()
    demo = make[make.index("\ndemo:"):]
    return re.search(r"slosh submit (\S+)", demo).group(1)


def test_the_demo_runs_at_the_validated_settings():
    """Issue 16: the demo is what a new user judges the tool by, so it runs the validated scheme
    at a validated resolution (it may pass the weakly-compressible limits: it says so)."""
    name = demo_case()
    assert name in builtin_names()
    case = load_case(name)
    assert case.water_depth / case.dr >= VALIDATED_H_OVER_DR[case.dims], name
    test_builtin_case_runs_the_default_scheme(name)
