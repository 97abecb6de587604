"""Reading and checking the CSV files of the experiments (DESIGN.md §3).

Every rule a user's file can break gives one InputError line that names the
file, the row (the file's line number) and the column; valid files of every
scene load with their defaults filled. The 10⁶-row trace takes about 2 s.
"""

import numpy as np
import pytest
from helpers.paths import REPO
from janssen.inference.errors import InputError
from janssen.inference.loading import KINDS, Dataset, load_dataset, load_datasets


def write(tmp_path, text, name="data.csv"):
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8", newline="")
    return path


def load_error(path) -> str:
    with pytest.raises(InputError) as info:
        load_dataset(path)
    message = str(info.value)
    assert "\n" not in message, f"message is not one line: {message!r}"
    assert str(path) in message, f"message does not name the file: {message!r}"
    return message


def assert_where(message, row, column):
    if row is not None:
        assert f"row {row}" in message, f"row {row} not named: {message!r}"
    if column is not None:
        assert f"column '{column}'" in message, f"column {column} not named: {message!r}"


# ------------------------------------------------------------------ valid input

def test_bom_crlf_whitespace_comments_and_blank_lines(tmp_path):
    text = ("\ufeff# force probe 40 kN/m\r\n"
            "  height_mm , force_N ,velocity_um_s \r\n"
            " 77 , 5.1 , 16\r\n"
            "# a note between rows\r\n"
            "\r\n"
            "100,\t7.2,100 \r\n"
            "\r\n   \r\n")
    data = load_dataset(write(tmp_path, text))
    assert (data.scene, data.kind) == ("column", "column")
    assert list(data.rows) == [3, 6]            # the file's own line numbers
    np.testing.assert_array_equal(data.values("height_mm"), [77.0, 100.0])
    np.testing.assert_array_equal(data.values("force_N"), [5.1, 7.2])
    assert data.n_rows == 2


def test_error_row_counts_comment_lines(tmp_path):
    path = write(tmp_path, "# c1\n# c2\nheight_mm,force_N\n77,5\n# c3\n80,-1\n")
    assert_where(load_error(path), row=6, column="force_N")


def test_no_trailing_newline_and_quoted_cells(tmp_path):
    data = load_dataset(write(tmp_path, 'height_mm,"force_N"\n"77", "5.5"\n80,6'))
    np.testing.assert_array_equal(data.values("force_N"), [5.5, 6.0])


def test_column_names_are_case_sensitive_with_a_suggestion(tmp_path):
    # units are case-sensitive (mN is not MN): a case variant is a near miss
    message = load_error(write(tmp_path, "height_mm,force_n\n77,5\n"))
    assert "did you mean 'force_N'" in message, message
    assert_where(message, row=1, column="force_n")


@pytest.mark.parametrize(("text", "scene", "kind"), [
    ("height_mm,force_N,direction,velocity_um_s,rh_pct,force_sd_N\n77,5,-1,16,42,0.1\n",
     "column", "column"),
    ("velocity_um_s,mu,rh_pct\n16,0.13,42\n", "slider", "slider"),
    ("velocity_um_s,friction_force_N,normal_force_N\n16,0.26,2\n", "slider", "slider"),
    ("velocity_um_s,force_max_N,force_min_N,height_mm,rh_pct,t_stick_s,regime,force_max_sd_N\n"
     "0.1,6,5,77,45,12,stick-slip,0.01\n", "stickslip", "stickslip"),
    ("tilt_deg\n9.6\n", "static", "tripod"),
    ("height_mm,force_N,friction,direction,force_sd_N\n77,3,static,-1,0.1\n",
     "static", "static_janssen"),
    ("time_s,force_N,velocity_um_s,rh_pct,height_mm,displacement_um\n0,5,1,40,77,0\n"
     "0.5,5.1,1,40,77,0.5\n", "trace", "trace"),
])
def test_each_scene_is_detected(tmp_path, text, scene, kind):
    data = load_dataset(write(tmp_path, text))
    assert (data.scene, data.kind) == (scene, kind)
    assert KINDS[kind].scene == scene
    numeric = [c for c in data.columns if c not in ("regime", "friction")]
    assert all(data.frame[c].dtype == np.float64 for c in numeric)


def test_trial_label_is_accepted_in_any_file(tmp_path):
    data = load_dataset(write(tmp_path, "trial,tilt_deg\n1,9.6\n 2b ,9.7\n"))
    assert data.kind == "tripod"
    assert data.values("trial").tolist() == ["1", "2b"]


def test_bundled_datasets_load():
    folder = REPO / "data"
    paths = sorted(folder.glob("*.csv"))
    if not paths:
        pytest.skip("no bundled datasets")
    scenes = {d.scene for d in load_datasets(paths)}
    assert scenes <= {"column", "slider", "stickslip", "slider_stickslip", "static",
                      "wall_stress"}, scenes


def test_defaults_are_filled(tmp_path):
    column = load_dataset(write(tmp_path, "height_mm,force_N\n77,5\n", "c.csv"))
    static = load_dataset(write(tmp_path, "height_mm,force_N,friction\n77,3, Static \n", "s.csv"))
    stick = load_dataset(write(tmp_path, "velocity_um_s,force_max_N,force_min_N\n1,6,5\n",
                               "k.csv"))
    assert column.values("direction").tolist() == [1.0]
    assert static.values("direction").tolist() == [-1.0]
    assert static.values("friction").tolist() == ["static"]
    assert stick.values("regime").tolist() == ["stick-slip"]


def test_slider_mu_from_friction_and_normal_force(tmp_path):
    data = load_dataset(write(tmp_path, "velocity_um_s,friction_force_N,normal_force_N\n"
                                        "1,0.26,2\n10,0.3,2\n"))
    np.testing.assert_allclose(data.values("mu"), [0.13, 0.15])


def test_steady_rows_may_leave_force_max_empty(tmp_path):
    data = load_dataset(write(tmp_path, "velocity_um_s,force_min_N,force_max_N,t_stick_s,regime\n"
                                        "0.1,5,6,10,stick-slip\n100,5,,,steady\n"))
    assert np.isnan(data.values("force_max_N")[1])
    assert data.values("regime").tolist() == ["stick-slip", "steady"]


def test_varies_and_load_datasets(tmp_path):
    a = write(tmp_path, "height_mm,force_N,velocity_um_s,rh_pct\n77,5,16,42\n80,6,100,42\n",
              "a.csv")
    b = write(tmp_path, "velocity_um_s,mu\n16,0.13\n", "b.csv")
    first, second = load_datasets([a, b])
    assert isinstance(first, Dataset) and second.scene == "slider"
    assert first.varies("velocity_um_s")
    assert not first.varies("rh_pct")            # one RH: no humidity slope
    assert not first.varies("force_sd_N")        # absent
    assert first.has("direction") and not first.has("force_sd_N")


def test_expect_rejects_another_scene(tmp_path):
    path = write(tmp_path, "velocity_um_s,mu\n16,0.13\n")
    assert load_dataset(path, expect="slider").kind == "slider"
    with pytest.raises(InputError, match="slider file; expected trace"):
        load_dataset(path, expect="trace")


def test_million_row_trace_loads(tmp_path):
    n = 1_000_000
    t = np.arange(n) * 1e-3
    force = 5.0 + 0.1 * np.sin(t)
    path = tmp_path / "trace.csv"
    np.savetxt(path, np.column_stack([t, force]), delimiter=",", fmt="%.6f",
               header="time_s,force_N", comments="")
    data = load_dataset(path)
    assert data.kind == "trace" and data.n_rows == n
    assert data.rows[-1] == n + 1


def test_million_row_trace_reports_bad_row(tmp_path):
    n = 1_000_000
    lines = ["time_s,force_N"] + [f"{i * 1e-3:.3f},5" for i in range(n)]
    lines[700_001] = "700.000,abc"
    path = write(tmp_path, "\n".join(lines) + "\n")
    assert_where(load_error(path), row=700_002, column="force_N")


# -------------------------------------------------------------------- bad input

COLUMN = "height_mm,force_N\n"
STICK = "velocity_um_s,force_max_N,force_min_N\n"

# (id, file content, row, column, words the message must hold)
BAD = [
    ("empty file", "", None, None, "empty"),
    ("only blanks", "\n  \n\n", None, None, "empty"),
    ("only comments", "# nothing\n# here\n", None, None, "no header"),
    ("header only", COLUMN, 1, None, "no data rows"),
    ("header and comments", COLUMN + "# later\n\n", 1, None, "no data rows"),
    ("bars", "height_mm|force_N\n77|5\n", 1, None, "wrong delimiter '|'"),
    ("spaces", "height_mm force_N\n77 5\n", 1, None, "wrong delimiter ' '"),
    ("two separators", "height_mm;force_N,rh_pct\n77;5;40\n", 1, None,
     "cannot tell the separator"),
    ("semicolon rows", COLUMN + "77;5\n", 2, "force_N", "fields separated by ';'"),
    ("empty header field", "height_mm,,force_N\n77,5,5\n", 1, None, "empty"),
    ("value under an empty trailing header field", "height_mm,force_N,\n77,5,3\n", 2, None,
     "empty but this row has a value"),
    ("duplicated column", "height_mm,force_N,force_N\n77,5,5\n", 1, "force_N", "duplicated"),
    ("duplicated as an alias", "height_mm,force_N,rh_pct,rh_pct_dry\n77,5,1,1\n", 1,
     "rh_pct", "duplicated"),
    ("near miss of a name", "height_mm,force_N,heigth_mm\n77,5,20\n", 1, "heigth_mm",
     "did you mean 'height_mm'"),
    ("missing required", "height_mm,velocity_um_s\n77,16\n", 1, "force_N",
     "missing column, required for a column file"),
    ("missing for static Janssen", "height_mm,friction\n77,static\n", 1, "force_N",
     "missing column, required for a static Janssen file"),
    ("missing for stickslip", "velocity_um_s,force_max_N\n1,6\n", 1, "force_min_N",
     "missing column, required for a stickslip file"),
    ("no scene", "foo,bar\n1,2\n", 1, None, "a column file needs height_mm, force_N"),
    ("ambiguous", "height_mm,force_N,velocity_um_s,force_max_N,force_min_N\n77,5,1,6,5\n",
     1, None, "several scenes"),
    ("mu and friction force", "velocity_um_s,mu,friction_force_N,normal_force_N\n1,.1,.2,2\n",
     1, "mu", "not both"),
    ("non-numeric", COLUMN + "77,5\n80,five\n", 3, "force_N", "'five' is not a number"),
    ("direction as a word", "height_mm,direction,force_N\n77,up,5\n", 2, "direction",
     "'up' is not a number; direction is +1 (piston pushed up"),
    ("quoted decimal comma", COLUMN + "77,5\n80,\"5,5\"\n", 3, "force_N",
     "a decimal comma? save the file with decimal points"),
    ("decimal comma in a comma file", COLUMN + "77,5\n80,5,5\n", 3, None,
     "decimal commas in a comma-separated file"),
    ("NaN required", COLUMN + "77,nan\n", 2, "force_N", "required"),
    ("empty required", COLUMN + "77,5\n,6\n", 3, "height_mm", "empty cell"),
    ("inf required", COLUMN + "77,inf\n", 2, "force_N", "not finite"),
    ("empty optional", COLUMN.strip() + ",rh_pct\n77,5,40\n80,6,\n", 3, "rh_pct",
     "optional column"),
    ("too many fields", COLUMN + "77,5\n80,6,7\n", 3, None, "3 fields, the header has 2"),
    ("too few fields", "height_mm,force_N,rh_pct\n77,5,40\n80,6\n", 3, "rh_pct",
     "2 fields, the header has 3"),
    ("zero height", COLUMN + "0,5\n", 2, "height_mm", "not positive"),
    ("negative velocity", "velocity_um_s,mu\n-1,0.1\n", 2, "velocity_um_s", "not positive"),
    ("negative force", COLUMN + "77,-5\n", 2, "force_N", "not positive"),
    ("zero force min", STICK + "1,6,0\n", 2, "force_min_N", "not positive"),
    ("zero sd", COLUMN.strip() + ",force_sd_N\n77,5,0\n", 2, "force_sd_N", "not positive"),
    ("zero stick time", STICK.strip() + ",t_stick_s\n1,6,5,0\n", 2, "t_stick_s", "not positive"),
    ("time step", "time_s,force_N\n0,5\n1,5\n1,5\n", 4, "time_s", "not increasing"),
    ("time backwards", "time_s,force_N\n0,5\n1,5\n0.5,5\n", 4, "time_s", "not increasing"),
    ("time backwards over a gap", "time_s,force_N\n0,5\n1,5\n,5\n0.5,5\n", 5, "time_s",
     "not increasing"),
    ("time infinite", "time_s,force_N\n0,5\ninf,5\n", 3, "time_s", "not finite"),
    ("RH above 100", "velocity_um_s,mu,rh_pct\n1,.1,40\n1,.1,140\n", 3, "rh_pct",
     "outside [0, 100]"),
    ("RH negative", "velocity_um_s,mu,rh_pct\n1,.1,-3\n", 2, "rh_pct", "outside [0, 100]"),
    ("RH fraction", "velocity_um_s,mu,rh_pct\n1,.1,0.42\n2,.1,0.53\n", 2, "rh_pct",
     "a fraction? multiply by 100; if these are percent (a dry run, RH <= 1 %), name the "
     "column rh_pct_dry"),
    ("direction", COLUMN.strip() + ",direction\n77,5,1\n80,5,0.5\n", 3, "direction",
     "not +1 or -1"),
    ("force max below min", STICK + "1,6,5\n1,4,5\n", 3, "force_max_N", "not above"),
    ("force max equal min", STICK + "1,5,5\n", 2, "force_max_N", "not above"),
    ("empty force max on stick-slip row", STICK.strip() + ",regime\n1,,5,stick-slip\n", 2,
     "force_max_N", "empty cell"),
    ("empty force max without regime", STICK + "1,,5\n", 2, "force_max_N", "empty cell"),
    ("regime", STICK.strip() + ",regime\n1,6,5,sliding\n", 2, "regime", "not one of"),
    ("tilt 90", "tilt_deg\n10\n90\n", 3, "tilt_deg", "outside (0, 90)"),
    ("tilt zero", "tilt_deg\n0\n", 2, "tilt_deg", "outside (0, 90)"),
    ("tilt radians", "tilt_deg\n0.17\n0.16\n", 2, "tilt_deg", "radians"),
    ("mu above 2", "velocity_um_s,mu\n1,2.5\n", 2, "mu", "outside (0, 2)"),
    ("mu zero", "velocity_um_s,mu\n1,0\n", 2, "mu", "outside (0, 2)"),
    ("mu from forces", "velocity_um_s,friction_force_N,normal_force_N\n1,5,2\n", 2,
     "friction_force_N", "outside (0, 2)"),
    ("friction not static", "height_mm,force_N,friction\n77,3,static\n77,3,dynamic\n", 3,
     "friction", "not 'static'"),
    ("height in metres", COLUMN + "0.077,5\n", 2, "height_mm", "looks like metres"),
    ("height in micrometres", COLUMN + "77000,5\n", 2, "height_mm", "looks like micrometres"),
    ("velocity in nm/s", "velocity_um_s,mu\n1,.1\n160000,.1\n", 3, "velocity_um_s",
     "looks like nm/s"),
    ("velocity in m/s", "velocity_um_s,mu\n1.6e-5,.1\n", 2, "velocity_um_s",
     "looks like metres per second"),
    ("force in mN", COLUMN + "77,52000\n", 2, "force_N", "looks like millinewtons"),
    ("unterminated quote", COLUMN + '77,"5\n80,6\n', 2, None, "quot"),
]


@pytest.mark.parametrize(("text", "row", "column", "words"), [b[1:] for b in BAD],
                         ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_naming_file_row_and_column(tmp_path, text, row, column, words):
    message = load_error(write(tmp_path, text))
    assert words in message, f"{words!r} not in {message!r}"
    assert_where(message, row, column)


def test_missing_file(tmp_path):
    assert "not found" in load_error(tmp_path / "nope.csv")


def test_directory(tmp_path):
    (tmp_path / "folder.csv").mkdir()
    assert "directory" in load_error(tmp_path / "folder.csv")


def test_unreadable_file(tmp_path, monkeypatch):
    path = write(tmp_path, COLUMN + "77,5\n")

    def deny(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(type(path), "read_bytes", deny)
    assert "Permission denied" in load_error(path)


def test_windows_1252_with_micro_sign_in_the_header_is_read(tmp_path):
    # a spreadsheet's plain "CSV" export: Latin-1/Windows-1252, µ as byte 0xB5
    path = write(tmp_path, b"height_mm,force_N,velocity_\xb5m_s\n77,5,16\n# 16 \xb5m/s\n")
    data = load_dataset(path)
    assert data.values("velocity_um_s").tolist() == [16.0]
    assert any("Windows-1252" in n for n in data.notes), data.notes


def test_neither_utf8_nor_windows_1252(tmp_path):
    path = write(tmp_path, b"height_mm,force_N\n77,5\n# \x81\n")  # 0x81: undefined in both
    message = load_error(path)
    assert "save it as CSV UTF-8" in message
    assert_where(message, row=3, column=None)


def test_binary_file(tmp_path):
    path = write(tmp_path, "height_mm,force_N\n77,5\n".encode("utf-16"))
    assert "NUL bytes" in load_error(path)


def test_bad_file_in_a_list_names_that_file(tmp_path):
    good = write(tmp_path, COLUMN + "77,5\n", "good.csv")
    bad = write(tmp_path, COLUMN + "77,x\n", "bad.csv")
    with pytest.raises(InputError, match="bad.csv, row 2, column 'force_N'"):
        load_datasets([good, bad])
