"""Every file a user may legitimately give fits (issue 11, DESIGN.md §3).

The column-combination test writes, for every kind of file, one file per
allowed combination of optional columns (the README's scene table), from the
bundled data, and runs ``janssen fit`` on it in-process with a tiny budget
(10 draws, one chain): each must exit 0. The same files saved with a UTF-8
BOM and CRLF line ends must load to the same numbers. Then the cases of the
issue: unknown columns ignored and named (``ignored_columns``), near misses
refused with "did you mean", European spreadsheet exports, a dry RH file,
a trace starting with a comment, ``--set`` of a product. 114 tests, 5.3 min
on two shared, loaded cores (load average ~6; ``pytest tests/inference/test_columns.py
--durations=30``), most of it compilation: the 50 combination files hold 20
model structures (the 16 stick-slip files two), and the session's
:func:`janssen.inference.reuse.across_fits` (``tests/conftest.py``) compiles each
once; the fits are the same bits as fresh builds (``test_reuse.py``).
"""

import itertools
import json

import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference import cli
from janssen.inference.errors import InputError
from janssen.inference.loading import load_dataset
from janssen.inference.reading import KINDS

DATA = REPO / "data"
TINY = ["--draws", "10", "--tune", "10", "--chains", "1", "--seed", "1", "--json"]


def _base(kind) -> pd.DataFrame:
    """A valid frame of ``kind`` holding every column the kind may hold."""
    if kind == "column":
        f = pd.read_csv(DATA / "column_velocity_rh.csv")
        return f.assign(direction=1, force_sd_N=0.01 * f["force_N"])
    if kind == "slider":
        return pd.read_csv(DATA / "slider_rh40.csv")
    if kind == "slider_forces":
        f = pd.read_csv(DATA / "slider_rh40.csv")
        return f.assign(friction_force_N=2 * f["mu"], normal_force_N=2.0).drop(columns="mu")
    if kind == "stickslip":
        return pd.read_csv(DATA / "stickslip.csv")
    if kind == "tripod":
        return pd.read_csv(DATA / "tripod.csv")
    if kind == "static_janssen":
        f = pd.read_csv(DATA / "static_janssen.csv")
        return f.assign(force_sd_N=0.01 * f["force_N"])
    if kind == "slider_stickslip":  # a slider on a spring (F_N µs(t) strength)
        return pd.DataFrame({"velocity_um_s": [100.0, 100.0, 300.0, 300.0],
                             "force_min_N": [0.08, 0.082, 0.08, 0.079],
                             "force_max_N": [0.121, 0.123, 0.117, 0.116],
                             "stiffness_N_m": 168.0, "normal_load_N": 0.3, "rh_pct": 40.0,
                             "t_stick_s": [24.0, 24.0, 7.0, 7.0]})
    if kind == "wall_stress":
        f = pd.read_csv(DATA / "wall_stress.csv")
        return f.assign(wall_stress_sd_Pa=0.02 * f["wall_stress_Pa"])
    if kind == "trace":
        f = pd.read_csv(DATA / "traces" / "trace_1um_s.csv")
        return f.assign(rh_pct=42.0)
    raise KeyError(kind)


#: Optional columns per kind that the README's scene table allows, beyond the
#: required ones (a trace needs velocity_um_s to be fitted: it sets kV).
OPTIONAL = {
    "column": ["direction", "velocity_um_s", "rh_pct", "force_sd_N"],
    "slider": ["rh_pct"],
    "slider_forces": ["rh_pct"],
    "stickslip": ["height_mm", "rh_pct", "regime", "t_stick_s"],
    "tripod": ["trial"],
    "static_janssen": ["direction", "force_sd_N"],
    "trace": ["rh_pct", "height_mm"],
    "slider_stickslip": ["rh_pct", "t_stick_s"],
    # rh_pct left out: one RH adds no parameter, only a covariate (8 more compiled
    # structures, ~40 s); the bundled wall_stress.csv, which holds it, fits in test_scenes
    "wall_stress": ["velocity_um_s", "direction", "wall_stress_sd_Pa"],
}
REQUIRED = {"column": ["height_mm", "force_N"], "slider": ["velocity_um_s", "mu"],
            "slider_forces": ["velocity_um_s", "friction_force_N", "normal_force_N"],
            "stickslip": ["velocity_um_s", "force_max_N", "force_min_N"],
            "tripod": ["tilt_deg"], "static_janssen": ["height_mm", "force_N", "friction"],
            "trace": ["time_s", "force_N", "velocity_um_s"],
            "slider_stickslip": ["velocity_um_s", "force_max_N", "force_min_N", "stiffness_N_m",
                                 "normal_load_N"],
            "wall_stress": ["height_mm", "sensor_height_mm", "wall_stress_Pa"]}
COMBINATIONS = [(kind, combo) for kind in OPTIONAL
                for n in range(len(OPTIONAL[kind]) + 1)
                for combo in itertools.combinations(OPTIONAL[kind], n)]


def _frame(kind, combo):
    f = _base(kind)[REQUIRED[kind] + list(combo)]
    if kind == "stickslip" and "regime" not in combo:
        # without a regime column every row is a stick-slip row
        f = f[_base(kind)["regime"].eq("stick-slip").to_numpy()]
    return f


def _write(path, frame, *, bom_crlf=False):
    text = frame.to_csv(index=False, lineterminator="\r\n" if bom_crlf else "\n")
    path.write_bytes((b"\xef\xbb\xbf" if bom_crlf else b"") + text.encode())
    return path


def _fit(capsys, *args):
    status = cli.main(["fit", *map(str, args), *TINY])
    out = capsys.readouterr()
    return status, out


def test_the_table_covers_every_kind():
    """The combinations above span every kind of :data:`KINDS` (a new kind must be added)."""
    covered = {"slider" if k == "slider_forces" else k for k in OPTIONAL}
    assert covered == set(KINDS), f"kinds without a combination test: {set(KINDS) - covered}"


@pytest.mark.parametrize(("kind", "combo"), COMBINATIONS,
                         ids=[f"{k}[{'+'.join(c) or 'required only'}]" for k, c in COMBINATIONS])
def test_every_allowed_combination_fits(tmp_path, capsys, kind, combo):
    path = _write(tmp_path / f"{kind}.csv", _frame(kind, combo))
    status, out = _fit(capsys, path)
    assert status == 0, f"{kind} with {combo or 'required columns only'}: exit {status}, " \
                        f"stderr {out.err!r}"
    result = json.loads(out.out)
    assert result["parameters"], "no parameter reported"
    if kind == "column" and "velocity_um_s" not in combo:
        assert "b" not in result["parameters"]
        assert any("no velocity_um_s" in a for a in result["assumed"][str(path)]), result


@pytest.mark.parametrize(("kind", "combo"), [c for c in COMBINATIONS if c[0] != "trace"],
                         ids=[f"{k}[{'+'.join(c) or 'required only'}]"
                              for k, c in COMBINATIONS if k != "trace"])
def test_bom_and_crlf_read_the_same_numbers(tmp_path, kind, combo):
    frame = _frame(kind, combo)
    plain = load_dataset(_write(tmp_path / "plain.csv", frame))
    windows = load_dataset(_write(tmp_path / "windows.csv", frame, bom_crlf=True))
    pd.testing.assert_frame_equal(plain.frame, windows.frame)
    assert list(plain.rows) == list(windows.rows)


@pytest.mark.parametrize("kind", ["column", "trace"])
def test_bom_crlf_files_fit(tmp_path, capsys, kind):
    combo = {"column": ("direction",), "trace": ()}[kind]
    path = _write(tmp_path / "w.csv", _frame(kind, combo), bom_crlf=True)
    status, out = _fit(capsys, path)
    assert status == 0, out.err


def test_issue_11_column_file_with_height_direction_force_only(tmp_path, capsys):
    """The issue's file: ``height_mm, direction, force_N`` was a KeyError (exit 1)."""
    path = _write(tmp_path / "c.csv", _base("column")[["height_mm", "direction", "force_N"]],
                  bom_crlf=True)
    status, out = _fit(capsys, path)
    assert status == 0, out.err
    assert set(json.loads(out.out)["parameters"]) == {"K", "mu_d_ref", "mu_d", "p",
                                                         "sigma_column"}


# ------------------------------------------------------------- unknown columns

def test_unknown_columns_are_ignored_named_once_and_listed(tmp_path, capsys):
    frame = _base("slider").assign(slip_mm=0.1, sample_id="s1", notes="ok")
    path = _write(tmp_path / "friction.csv", frame)
    status, out = _fit(capsys, path)
    assert status == 0, out.err
    notes = [line for line in out.err.splitlines() if "ignored columns" in line]
    assert len(notes) == 1 and "slip_mm, sample_id, notes" in notes[0], out.err
    assert json.loads(out.out)["ignored_columns"] == {str(path): ["slip_mm", "sample_id",
                                                                  "notes"]}


def test_fit_json_lists_ignored_columns(tmp_path, capsys):
    path = _write(tmp_path / "c.csv", _base("column").assign(slip_mm=0.2))
    status = cli.main(["fit", str(path), *TINY[:-1], "--out", str(tmp_path / "out")])
    assert status == 0, capsys.readouterr().err
    written = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert written["ignored_columns"] == {str(path): ["slip_mm"]}


@pytest.mark.parametrize(("name", "meant"), [("force_n", "force_N"),
                                             ("velocity_um_S", "velocity_um_s"),
                                             ("heigth_mm", "height_mm"),
                                             ("force", "force_N")])
def test_a_near_miss_is_an_error_with_a_suggestion(tmp_path, capsys, name, meant):
    frame = _base("column").rename(columns={meant: name}) if meant in _base("column") \
        else _base("column")
    path = _write(tmp_path / "c.csv", frame)
    status, out = _fit(capsys, path)
    lines = out.err.strip().splitlines()
    assert status == 2 and len(lines) == 1, out.err
    assert f"column '{name}'" in lines[0] and f"did you mean '{meant}'" in lines[0], lines[0]
    assert out.out == ""


# ------------------------------------------------------------ European locale

def _european(frame) -> bytes:
    text = frame.to_csv(index=False, sep=";", decimal=",")
    return text.encode("cp1252")


def test_a_european_export_is_read_as_the_same_numbers(tmp_path):
    frame = _base("column")[["height_mm", "velocity_um_s", "rh_pct", "force_N"]]
    plain = load_dataset(_write(tmp_path / "plain.csv", frame))
    (tmp_path / "eu.csv").write_bytes(_european(frame.rename(
        columns={"velocity_um_s": "velocity_\u00b5m_s"})))
    eu = load_dataset(tmp_path / "eu.csv")
    pd.testing.assert_frame_equal(plain.frame, eu.frame)
    assert any("decimal commas" in n for n in eu.notes), eu.notes
    assert any("Windows-1252" in n for n in eu.notes), eu.notes


def test_a_european_trace_reads_its_decimal_commas(tmp_path):
    frame = _base("trace").head(100)
    (tmp_path / "t.csv").write_bytes(_european(frame))
    data = load_dataset(tmp_path / "t.csv")
    np.testing.assert_array_equal(data.values("force_N"), frame["force_N"].to_numpy())


@pytest.mark.parametrize(("text", "row", "words"), [
    # thousands separators with decimal commas: 1.234,5 is refused, not read as 1.234
    ("height_mm;force_N\n77;5,1\n1.234,5;6,2\n", 3, "decimal point in a file with decimal"),
    # decimal commas in a comma-separated file: never taken as separators
    ("height_mm,force_N\n77,5,1\n80,6,2\n", 2, "decimal commas in a comma-separated file"),
    # a one-column file cannot tell; the cell is refused with the conversion
    ('tilt_deg\n"9,6"\n', 2, "a decimal comma? save the file with decimal points"),
])
def test_an_ambiguous_european_file_is_refused_with_the_conversion(tmp_path, text, row, words):
    path = tmp_path / "x.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_dataset(path)
    message = str(info.value)
    assert words in message and f"row {row}" in message, message


# ------------------------------------------------------------------ dry RH

def test_dry_rh_is_refused_as_a_fraction_with_the_way_out(tmp_path, capsys):
    frame = _base("slider").assign(rh_pct=0.8)
    status, out = _fit(capsys, _write(tmp_path / "dry.csv", frame))
    assert status == 2 and "name the column rh_pct_dry" in out.err, out.err
    path = _write(tmp_path / "dry_ok.csv", frame.rename(columns={"rh_pct": "rh_pct_dry"}))
    data = load_dataset(path)
    assert data.values("rh_pct").tolist() == [0.8] * len(frame)
    status, out = _fit(capsys, path)
    assert status == 0, out.err


# ------------------------------------------------------------------ traces

def test_a_trace_starting_with_comments_is_read_with_file_row_numbers(tmp_path, capsys):
    frame = _base("trace").head(400)
    text = "# probe 40 kN/m\n# exported by hand\n" + frame.to_csv(index=False)
    lines = text.splitlines()
    lines[10] = lines[10].split(",")[0] + ",,1,77,42"   # a missing sample: dropped
    path = tmp_path / "t.csv"
    path.write_text("\n".join(lines) + "\n")
    data = load_dataset(path)
    assert data.kind == "trace" and data.rows[0] == 4, data.rows[:3]
    assert np.isnan(data.values("force_N")[10 - 3])
    lines[20] = lines[20].split(",")[0] + ",abc,1,77,42"
    path.write_text("\n".join(lines) + "\n")
    status = cli.main(["events", str(path), "-o", str(tmp_path / "e.csv")])
    err = capsys.readouterr().err
    assert status == 2 and "row 21, column 'force_N'" in err, err


# ------------------------------------------------------------- --set product

def test_set_product_fixes_it_in_fit_and_is_accepted_by_check(tmp_path, capsys):
    path = DATA / "column_height_16um.csv"
    status, out = _fit(capsys, path, "--set", "p=0.14")
    assert status == 0, out.err
    result = json.loads(out.out)
    assert result["fixed"] == {"p": 0.14} and "p" not in result["parameters"], result
    k, mu = result["parameters"]["K"]["mean"], result["parameters"]["mu_d_ref"]["mean"]
    # mu_d_ref = p/K draw by draw: the means agree to the spread of K (~5 %)
    assert abs(k * mu / 0.14 - 1) < 0.01, f"K·mu_d_ref = {k * mu:.4f}, fixed p = 0.14"
    assert cli.main(["check", str(path), "--set", "p=0.14"]) == 0
    assert "p = K·mu_d_ref fixed at 0.14" in capsys.readouterr().out
    for command in (["fit", *TINY], ["check"]):
        status = cli.main([command[0], str(path), "--set", "p=0.14", "--set", "mu_d_ref=0.13",
                           *command[1:]])
        err = capsys.readouterr().err
        assert status == 2 and "give one" in err, (command[0], err)
    status = cli.main(["check", str(path), "--set", "p_s0=0.2"])
    assert status == 2 and "not a parameter" in capsys.readouterr().err
