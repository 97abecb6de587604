"""Headers as lab files write them: other units, units in brackets, spreadsheet leftovers.

Each file below holds the same numbers as a plain file in the toolkit's own
units, written another way; it must load to the same values (converted by
the factor its unit states, which the test writes down independently of the
reader's table), with a note saying what was converted or dropped.
"""

import numpy as np
import pytest
from janssen.inference.errors import InputError
from janssen.inference.loading import load_dataset

PLAIN = "height_mm,direction,velocity_um_s,rh_pct,force_N\n10,1,16,42,0.53\n20,-1,16,42,1.15\n"


def _write(tmp_path, text, name="data.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8", newline="")
    return path


def _read_as_plain(tmp_path, text) -> str:
    """Load ``text`` and the plain file; assert the same values; return the notes."""
    plain = load_dataset(_write(tmp_path, PLAIN, "plain.csv"))
    data = load_dataset(_write(tmp_path, text))
    for name in ("height_mm", "direction", "velocity_um_s", "rh_pct", "force_N"):
        np.testing.assert_allclose(data.values(name), plain.values(name), rtol=1e-12,
                                   err_msg=f"{name} differs from the plain file")
    return " ".join(data.notes)


@pytest.mark.parametrize("header", [
    "height_cm,direction,velocity_nm_s,rh_pct,force_mN",
    "Height (cm),Direction,Velocity [nm/s],RH (%),Force (mN)",
])
def test_other_units_are_converted_to_the_same_numbers(tmp_path, header):
    # 10 mm = 1 cm; 16 µm/s = 16000 nm/s; 0.53 N = 530 mN
    notes = _read_as_plain(tmp_path, header + "\n1,1,16000,42,530\n2,-1,16000,42,1150\n")
    assert "read as height_mm (x 10)" in notes and "read as force_N (x 0.001)" in notes, notes


def test_units_in_brackets_in_the_column_own_units(tmp_path):
    text = "Height (mm),Direction,Velocity (µm/s),RH (%),Force [N]\n10,1,16,42,0.53\n" \
           "20,-1,16,42,1.15\n"
    notes = _read_as_plain(tmp_path, text)
    assert notes == "", notes


def test_a_trace_in_milliseconds_and_millinewtons(tmp_path):
    text = "time_ms,force_mN\n0,100\n0.5,100.2\n1.0,100.4\n"
    data = load_dataset(_write(tmp_path, text))
    np.testing.assert_allclose(data.values("time_s"), [0.0, 5e-4, 1e-3], rtol=1e-12)
    np.testing.assert_allclose(data.values("force_N"), [0.1, 0.1002, 0.1004], rtol=1e-12)


def test_a_converted_value_still_meets_the_plausibility_rules(tmp_path):
    # 0.05 cm = 0.5 mm: implausibly small for a column height, named in mm
    path = _write(tmp_path, "height_cm,force_N\n0.05,0.5\n")
    with pytest.raises(InputError, match="implausibly small"):
        load_dataset(path)


@pytest.mark.parametrize(("header", "meant"), [("force_n", "force_N"),
                                               ("force_MN", "force_N"),
                                               ("Force (n)", "force_N")])
def test_a_unit_in_the_wrong_case_is_still_a_near_miss(tmp_path, header, meant):
    path = _write(tmp_path, f"height_mm,{header}\n10,0.5\n")
    with pytest.raises(InputError, match=f"did you mean '{meant}'"):
        load_dataset(path)


def test_spreadsheet_trailing_empty_columns_and_separator_lines(tmp_path):
    lines = PLAIN.strip().split("\n")
    notes = _read_as_plain(tmp_path, "\n".join(line + ",," for line in lines)
                           + "\n,,,,,,\n,,,,,,\n")
    assert "2 empty unnamed columns dropped" in notes and "2 lines of separators" in notes, notes


def test_a_row_numbers_still_count_the_dropped_lines(tmp_path):
    # the bad force is on line 4 of the file, after a line of separators
    text = "height_mm,force_N,\n10,0.5,\n,,\n20,-1,\n"
    with pytest.raises(InputError, match="row 4") as info:
        load_dataset(_write(tmp_path, text))
    assert "not positive" in str(info.value), info.value


# --- plausible magnitudes: the same range whatever unit the header writes -----------

def test_a_9_m_column_reads_in_metres_and_in_millimetres(tmp_path):
    """A 9 m silo is a Janssen column: in height_m it is metres, and 9000 in height_mm
    is a plausible height in mm (both were refused: "looks like micrometres")."""
    for text in ("height_m,direction,force_N\n0.077,-1,2.2\n9,-1,3.1\n",
                 "height_mm,direction,force_N\n77,-1,2.2\n9000,-1,3.1\n"):
        data = load_dataset(_write(tmp_path, text))
        np.testing.assert_allclose(data.values("height_mm"), [77.0, 9000.0], rtol=1e-12)


@pytest.mark.parametrize(("text", "column", "words"), [
    # only micrometres make 77000 a plausible height: named alone
    ("height_mm,force_N\n77000,5\n", "height_mm",
     "height 77000 mm is implausibly large (over 50 m, taller than a silo): looks like "
     "micrometres (77 mm as height_um)"),
    # 0.5 is a plausible height in m and in cm: both named, neither claimed
    ("height_mm,force_N\n0.5,5\n", "height_mm",
     "height 0.5 mm is implausibly small (under 1 mm, less than a bead: not a column): "
     "looks like metres (500 mm as height_m) or centimetres (5 mm as height_cm)"),
    # a value in a unit-suffixed column is named in that unit
    ("height_m,force_N\n200,5\n", "height_m",
     "height 200 m is implausibly large (over 50 m, taller than a silo): looks like "
     "centimetres (2 m as height_cm) or millimetres (200 mm as height_mm)"),
    ("height_mm,force_kN\n77,20\n", "force_kN",
     "force 20 kN is implausibly large (over 10 kN, beyond the force probes of these "
     "experiments): looks like newtons (20 N as force_N) or millinewtons (20 mN as "
     "force_mN) or micronewtons (20 µN as force_uN)"),
    ("velocity_mm_s,mu\n200,0.1\n", "velocity_mm_s",
     "velocity 200 mm/s is implausibly fast (over 10 cm/s): looks like µm/s (200 µm/s as "
     "velocity_um_s) or nm/s (200 nm/s as velocity_nm_s)"),
    ("height_mm,force_N\n1e12,5\n", "height_mm",
     "height 1e+12 mm is implausibly large (over 50 m, taller than a silo): not a "
     "plausible height in any of m, cm, mm, µm, nm"),
])
def test_an_implausible_value_says_what_it_would_be_in_the_other_units(tmp_path, text,
                                                                      column, words):
    with pytest.raises(InputError) as err:
        load_dataset(_write(tmp_path, text))
    message = str(err.value)
    assert f"row 2, column '{column}': {words}" in message, message
    assert len(message.splitlines()) == 1, message
