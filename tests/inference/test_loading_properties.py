"""Property-based tests of the CSV loader and of ``janssen fit`` on malformed files.

Hypothesis generates files a user might really produce by mistake, and
worse: random bytes, random text, valid files with one bad cell, a row with
a field too many or too few, and mutated headers (a duplicated, missing,
near-miss or empty column, a bar delimiter); unknown columns are ignored.
The property is DESIGN.md §3's contract:
:func:`janssen.inference.loading.load_dataset` either returns a dataset or
raises :class:`~janssen.inference.errors.InputError` whose message is one
line (never another exception), and every file built to
break a rule raises. A handful of such files go through ``janssen fit
BAD.csv --out DIR`` in a subprocess: exit status 2, one line on stderr, no
traceback, ``DIR`` not created. About 20 s in all.
"""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from janssen.inference.errors import InputError
from janssen.inference.loading import load_dataset

#: Derandomised: the suite draws the same examples on every machine, so that a fresh
#: clone passes or fails alike (a random draw once failed on one clone only). A bug
#: hunt over new examples: ``JANSSEN_HYPOTHESIS_EXPLORE=1 pytest this file
#: --hypothesis-seed=N`` for several N.
EXPLORE = os.environ.get("JANSSEN_HYPOTHESIS_EXPLORE") == "1"
FAST = settings(max_examples=150, deadline=None, database=None, derandomize=not EXPLORE,
                suppress_health_check=[HealthCheck.too_slow])

#: Valid files: per kind, each column with a few valid cells.
VALID = {
    "column": {"height_mm": ["10", "77", "150.5"], "force_N": ["0.8", "7.2", "12"],
               "direction": ["1", "-1", "+1"], "velocity_um_s": ["0.01", "16", "100"],
               "rh_pct": ["2", "42", "72.5"]},
    "slider": {"velocity_um_s": ["0.1", "1", "1e2"], "mu": ["0.09", "0.12", "1.5"],
               "rh_pct": ["40", "40.0"]},
    "stickslip": {"velocity_um_s": ["0.005", "1", "4"], "force_min_N": ["5.5", "6.0"],
                  "force_max_N": ["7", "9.5", "11"], "height_mm": ["77"]},
    "tripod": {"trial": ["1", "a", "x-2"], "tilt_deg": ["9.6", "10", "8.75"]},
    "static_janssen": {"height_mm": ["10", "150"], "force_N": ["0.5", "2.3"],
                       "friction": ["static", "Static"], "direction": ["-1"]},
}
#: Required columns whose loss leaves a header that no kind accepts.
DROPPABLE = {"column": ["height_mm", "force_N"], "slider": ["velocity_um_s", "mu"],
             "stickslip": ["velocity_um_s", "force_min_N", "force_max_N"],
             "tripod": ["tilt_deg"], "static_janssen": ["height_mm", "force_N"]}
#: Cells that break a rule in any numeric column.
BAD_NUMBERS = ["abc", "", "nan", "NaN", "inf", "-inf", "1e999", "1.2.3", "0x10", "--1", "½",
               "1 2", "7,", '"', "1;2", "\t",
               # line-breaking characters inside a cell (str.splitlines breaks at them)
               "1\x0c2", "a\u2028b", "x\x85y", "1\x1e2", "1\x0b5"]
#: Cells that break the rule of one column whatever the others hold.
BAD_BY_COLUMN = {"height_mm": ["-3", "0", "0.05", "1e5"], "force_N": ["0", "-1", "2e4"],
                 "force_max_N": ["0.1"],  # below every force_min_N
                 "velocity_um_s": ["0", "-16", "1e-6", "1e6"],
                 "rh_pct": ["-1", "101"], "direction": ["0", "2", "-0.5"],
                 "mu": ["0", "-0.1", "2", "3"], "tilt_deg": ["0", "90", "-5", "120"],
                 "friction": ["dynamic", "", "stat"]}


def one_line(err: Exception) -> str:
    text = str(err)
    # str.splitlines: what a reader of stderr counts as lines (\n, \r, \v, \f, \x1c-\x1e,
    # \x85, \u2028, \u2029 all break a line)
    assert len(text.splitlines()) == 1, f"not one line: {text!r}"
    assert "Traceback" not in text
    return text


def load_bytes(data: bytes):
    """``load_dataset`` on a file holding ``data``: the Dataset or the InputError."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "data.csv"
        path.write_bytes(data)
        try:
            return load_dataset(path)
        except InputError as err:
            one_line(err)
            return err


@st.composite
def valid_grid(draw):
    kind = draw(st.sampled_from(sorted(VALID)))
    columns = VALID[kind]
    header = draw(st.permutations(list(columns)))
    n_rows = draw(st.integers(1, 6))
    rows = [[draw(st.sampled_from(columns[c])) for c in header] for _ in range(n_rows)]
    return kind, header, rows


def to_csv(header, rows, *, sep=",") -> bytes:
    return ("\n".join(sep.join(r) for r in [header, *rows]) + "\n").encode()


@st.composite
def bad_cell_file(draw):
    """A valid file with one cell replaced by one that breaks a rule."""
    kind, header, rows = draw(valid_grid())
    numeric = [c for c in header if c not in ("trial",)]
    column = draw(st.sampled_from(numeric))
    pool = BAD_BY_COLUMN.get(column, []) + ([] if column == "friction" else BAD_NUMBERS)
    cell = draw(st.sampled_from(pool))
    i = draw(st.integers(0, len(rows) - 1))
    rows[i][header.index(column)] = cell
    return to_csv(header, rows)


@st.composite
def bad_row_file(draw):
    """A valid file with one row holding a field too many or too few."""
    kind, header, rows = draw(valid_grid())
    i = draw(st.integers(0, len(rows) - 1))
    if draw(st.booleans()) or len(rows[i]) == 1:
        rows[i] = rows[i] + ["1"]
    else:
        rows[i] = rows[i][:-1]
    return to_csv(header, rows)


@st.composite
def bad_header_file(draw):
    """A valid file whose header breaks a rule."""
    kind, header, rows = draw(valid_grid())
    how = draw(st.sampled_from(["duplicate", "drop", "near miss", "empty", "bars"]))
    if how == "duplicate":
        name = draw(st.sampled_from(header))
        header, rows = header + [name.upper()], [r + [r[header.index(name)]] for r in rows]
    elif how == "drop":
        name = draw(st.sampled_from(DROPPABLE[kind]))
        j = header.index(name)
        header, rows = header[:j] + header[j + 1:], [r[:j] + r[j + 1:] for r in rows]
    elif how == "near miss":
        # (not "height_m": since units convert, that is the height in metres)
        name = draw(st.sampled_from(["force", "heigth_mm", "velocity", "Force_N", "tilt_de",
                                     "force\u2029N"]))
        header, rows = header + [name], [r + ["1"] for r in rows]
    elif how == "empty":
        header, rows = header + [""], [r + ["1"] for r in rows]
    else:
        return to_csv(header, rows, sep="|")
    return to_csv(header, rows)


@FAST
@given(valid_grid())
def test_the_unbroken_files_load(grid):
    """The base of every mutation below is valid, so each mutation is what fails."""
    kind, header, rows = grid
    result = load_bytes(to_csv(header, rows))
    assert not isinstance(result, InputError), f"valid {kind} file rejected: {result}"
    assert result.kind == kind and result.n_rows == len(rows)


@FAST
@given(valid_grid(), st.sampled_from(["colour", "x", "slip_mm", "sample_id", "a\x0bb"]))
def test_unknown_columns_are_ignored_and_listed(grid, name):
    kind, header, rows = grid
    result = load_bytes(to_csv(header + [name], [r + ["1"] for r in rows]))
    assert not isinstance(result, InputError), f"{kind} file with {name!r} rejected: {result}"
    assert result.kind == kind and result.ignored == (name,), result.ignored


@FAST
@given(st.binary(max_size=600))
def test_random_bytes_give_a_one_line_input_error(data):
    load_bytes(data)  # a Dataset or a one-line InputError, nothing else


@FAST
@given(st.text(max_size=400))
def test_random_text_gives_a_one_line_input_error(text):
    load_bytes(text.encode("utf-8"))


@FAST
@given(st.lists(st.lists(st.text(st.characters(exclude_characters="\n\r,",
                                              exclude_categories=["Cs"]), max_size=6),
                         min_size=1, max_size=5), min_size=1, max_size=6),
       st.sampled_from([list(VALID[k]) for k in sorted(VALID)]))
def test_random_grids_under_a_real_header(cells, header):
    """Arbitrary cells (any characters but the separators) under a scene's header."""
    rows = [(row * len(header))[:len(header)] for row in cells]
    load_bytes(to_csv(header, rows))


@FAST
@given(st.one_of(bad_cell_file(), bad_row_file(), bad_header_file()))
def test_every_broken_file_raises_one_line(data):
    result = load_bytes(data)
    assert isinstance(result, InputError), (
        f"accepted a broken file:\n{data.decode(errors='replace')}")


@settings(max_examples=6, deadline=None, database=None, derandomize=not EXPLORE,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(bad_cell_file(), bad_header_file(), st.binary(min_size=1, max_size=200)))
def test_janssen_fit_on_a_broken_file_exits_2_with_one_line(data):
    with tempfile.TemporaryDirectory() as folder:
        bad, out = Path(folder) / "BAD.csv", Path(folder) / "DIR"
        bad.write_bytes(data)
        proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "fit", str(bad),
                               "--out", str(out)], capture_output=True, text=True, timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (proc.returncode, proc.stderr)
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert lines[0].startswith("janssen: error: ") and "BAD.csv" in lines[0], lines[0]
        assert proc.stdout == ""
        assert not out.exists(), "the output folder was created for a bad input"
