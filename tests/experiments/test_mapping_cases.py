"""Import-mapping cases are disjoint: their order can never change which goal square a file gets.

With first-match-wins, the authors' mapping written with a catch-all case before the
vertical one scored the vertical 24-in files against the horizontal day's square
(317–322 mm instead of 3–11 mm) without a word. Overlapping cases are now an error; the
real, disjoint mapping gives the same trials in either order on the real files.
"""

from pathlib import Path

import numpy as np
import pytest

from longreach.errors import ConfigError
from longreach.experiments.importers import import_files, load_mapping, parse_name
from longreach.experiments.tube import evaluate_run

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "experiments" / "giraf_grid.toml"
H_CASE = '''  [[patterns.cases]]
  match = { day = "0722", suffix = "" }
  pitch_deg = 0.0
  reference = "GIRAF/grid/goals/0722_OPTIMAL_SQUARE.csv"
'''
V_CASE = '''  [[patterns.cases]]
  match = { day = "0723", suffix = "_vert" }
  pitch_deg = 90.0
  reference = "GIRAF/grid/goals/0723_VERT_OPTIMAL_SQUARE.csv"
'''


def _mapping(tmp_path, giraf, cases: list[str], name: str) -> Path:
    """The shipped mapping with its [[patterns.cases]] replaced by ``cases`` (in that order)."""
    text = SHIPPED.read_text()
    head, _, rest = text.partition("  # day 0722")
    tail = rest[rest.index("# Raw NatNet logs"):]
    body = head + "".join(cases) + "\n" + tail
    p = tmp_path / name
    p.write_text(body.replace("GIRAF", str(giraf)))
    return p


def test_the_shipped_mapping_has_the_two_cases_this_test_reorders(giraf):
    m = load_mapping(SHIPPED)
    assert [c["match"] for c in m.patterns[0].cases] == [{"day": "0722", "suffix": ""},
                                                        {"day": "0723", "suffix": "_vert"}]


def test_disjoint_cases_give_the_same_trials_in_either_order(tmp_path, giraf):
    files = sorted((giraf / "grid" / "processed").glob("*_CONVERTED.csv"))
    assert len(files) == 50
    a = load_mapping(_mapping(tmp_path, giraf, [H_CASE, V_CASE], "hv.toml"))
    b = load_mapping(_mapping(tmp_path, giraf, [V_CASE, H_CASE], "vh.toml"))
    for f in files:
        ca, cb = parse_name(a, f), parse_name(b, f)
        assert ca["pitch_deg"] == cb["pitch_deg"] == (90.0 if "_vert" in f.name else 0.0)
        assert ca["reference"] == cb["reference"]
        assert ("VERT" in ca["reference"]) == ("_vert" in f.name)


@pytest.mark.realdata
def test_the_24in_files_score_3_to_11_mm_in_either_order(tmp_path, giraf):
    files = sorted((giraf / "grid" / "processed").glob("*_length_24in_*_CONVERTED.csv"))
    assert len(files) == 10
    errors = []
    for name, cases in (("hv.toml", [H_CASE, V_CASE]), ("vh.toml", [V_CASE, H_CASE])):
        res = import_files(files, load_mapping(_mapping(tmp_path, giraf, cases, name)))
        rep = evaluate_run(res.trials, res.samples, res.references)
        e = rep.conditions.sort_values(["pitch_deg", "speed_mm_s"])["e_m"].to_numpy()
        assert len(e) == 10
        assert np.all((e > 0.002) & (e < 0.012)), e  # the truth is 3-11 mm, never ~0.3 m
        errors.append(e)
    np.testing.assert_array_equal(errors[0], errors[1])


CATCH_ALL = '''  [[patterns.cases]]
  match = {}
  pitch_deg = 0.0
  reference = "GIRAF/grid/goals/0722_OPTIMAL_SQUARE.csv"
'''
VERT_ONLY = '''  [[patterns.cases]]
  match = { suffix = "_vert" }
  pitch_deg = 90.0
  reference = "GIRAF/grid/goals/0723_VERT_OPTIMAL_SQUARE.csv"
'''
DAY_0723 = '''  [[patterns.cases]]
  match = { day = "0723" }
  pitch_deg = 90.0
  reference = "GIRAF/grid/goals/0723_VERT_OPTIMAL_SQUARE.csv"
'''


@pytest.mark.parametrize("cases", [[CATCH_ALL, VERT_ONLY], [VERT_ONLY, CATCH_ALL], [DAY_0723, VERT_ONLY],
                                   [VERT_ONLY, DAY_0723]])
def test_overlapping_cases_are_an_error_in_either_order(tmp_path, giraf, cases):
    p = _mapping(tmp_path, giraf, cases, "overlap.toml")
    with pytest.raises(ConfigError) as info:
        load_mapping(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: [[patterns]] #1") and "cases #1" in msg and "#2" in msg and "overlap" in msg
    assert "suffix='_vert'" in msg and "\n" not in msg


def test_cases_that_differ_in_a_shared_field_are_disjoint(tmp_path, giraf):
    one = VERT_ONLY
    other = one.replace('suffix = "_vert"', 'suffix = ""').replace("90.0", "0.0").replace("0723_VERT", "0722")
    m = load_mapping(_mapping(tmp_path, giraf, [other, one], "suffix.toml"))
    f = Path("0723_length_24in_speed_2X_vert_CONVERTED.csv")
    assert parse_name(m, f)["pitch_deg"] == 90.0
    assert parse_name(m, Path("0722_length_24in_speed_2X_CONVERTED.csv"))["pitch_deg"] == 0.0
