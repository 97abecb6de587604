"""``janssen fit`` and ``janssen check`` end to end, in subprocesses.

Plumbing tests use tiny budgets (100 draws); they check what a user sees:
the table, the JSON contract of DESIGN.md §6, the files under ``--out``,
exit codes, and that bad input leaves nothing behind.
"""

import json
import subprocess
import sys

import pytest
import scene_data as sd
from janssen.data import path as data_path

TINY = ["--draws", "100", "--tune", "200", "--chains", "2", "--seed", "5"]


def janssen(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "janssen.inference.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def one_line_error(proc):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1, f"expected one line on stderr, got: {proc.stderr!r}"
    assert "Traceback" not in proc.stderr
    return lines[0]


@pytest.fixture(scope="module")
def json_fit():
    proc = janssen("fit", data_path("column_height_16um.csv"), *TINY, "--json")
    assert proc.returncode == 0, proc.stderr
    return proc


def test_json_is_the_only_stdout_and_has_the_contract(json_fit):
    result = json.loads(json_fit.stdout)  # the whole stdout is one JSON object
    assert result["scene"] == ["column"] and result["engine"] == "nuts"
    assert result["ci_prob"] == 0.94
    assert set(result["parameters"]) == {"K", "mu_d_ref", "p", "sigma_column"}
    for name, s in result["parameters"].items():
        assert set(s) == {"mean", "sd", "ci_low", "ci_high", "ess_bulk", "r_hat"}, name
        assert s["ci_low"] < s["mean"] < s["ci_high"], (name, s)
    assert set(result["diagnostics"]) == {"divergences", "max_r_hat", "min_ess_bulk", "ok"}
    assert result["constants"]["radius_m"] == 0.018
    assert result["timing"]["wall_s"] >= result["timing"]["sample_s"] > 0


def test_same_seed_same_numbers(json_fit):
    again = janssen("fit", data_path("column_height_16um.csv"), *TINY, "--json")
    assert json.loads(again.stdout)["parameters"] == json.loads(json_fit.stdout)["parameters"]


def test_table_and_outputs(tmp_path):
    out = tmp_path / "fit"
    proc = janssen("fit", data_path("column_height_16um.csv"), *TINY, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "parameter" in proc.stdout and "diagnostics" in proc.stdout
    assert "mu_d_ref" in proc.stdout
    names = {p.name for p in out.iterdir()}
    assert {"posterior.nc", "summary.csv", "fit.json", "column.png", "pairs.png"} <= names
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temp left over"
    import xarray as xr

    tree = xr.open_datatree(out / "posterior.nc")
    assert {"posterior", "posterior_predictive", "log_likelihood", "observed_data",
            "sample_stats"} <= set(tree.children)


def test_default_dataset_when_no_file_is_given():
    proc = janssen("fit", *TINY, "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["inputs"][0].endswith("column_height_16um.csv")


def test_strict_exits_3_when_diagnostics_fail():
    proc = janssen("fit", data_path("column_height_16um.csv"), "--draws", "20", "--tune",
                   "20", "--chains", "2", "--strict", "--json")
    assert proc.returncode == 3, (proc.returncode, proc.stderr)
    assert json.loads(proc.stdout)["diagnostics"]["ok"] is False


def test_prior_and_set_options(tmp_path):
    path = data_path("column_height_16um.csv")
    proc = janssen("fit", path, *TINY, "--json", "--prior", "K=TruncatedNormal(1.0, 0.01, "
                   "lower=0)", "--set", "sigma_column=0.005")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert abs(result["parameters"]["K"]["mean"] - 1.0) < 0.01
    assert "sigma_column" not in result["parameters"]
    assert result["fixed"] == {"sigma_column": 0.005}


@pytest.mark.parametrize("args, needle", [
    (["--set", "beta_s=0.02"], "not a parameter of this model"),
    (["--set", "K"], "expected NAME=VALUE"),
    (["--prior", "K=Normal(1, 0.1)"], "must be positive"),
    (["--prior", "nope=Normal(0, 1)"], "unknown parameter"),
    (["--prior", "b=Wobbly(1)"], "unknown distribution"),
    (["--draws", "0"], "--draws must be at least 1"),
    (["--engine", "magic"], "invalid choice"),
    (["--set", "radius_m=-1"], "not physical"),
])
def test_bad_options_are_one_line_exit_2(tmp_path, args, needle):
    out = tmp_path / "never"
    proc = janssen("fit", data_path("column_height_16um.csv"), *args, "--out", out)
    assert needle in one_line_error(proc)
    assert not out.exists()


def test_bad_file_names_file_row_and_column_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("height_mm,force_N\n10,1.0\n20,abc\n")
    out = tmp_path / "out"
    line = one_line_error(janssen("fit", bad, "--out", out))
    assert "bad.csv" in line and "row 3" in line and "force_N" in line
    assert not out.exists()


def test_check_lists_scenes_parameters_and_priors(tmp_path):
    proc = janssen("check", sd.column_velocity(tmp_path), data_path("tripod.csv"))
    assert proc.returncode == 0, proc.stderr
    for word in ("scene column", "scene static", "b ", "c_rh", "mu_s_static",
                 "TruncatedNormal", "sampled as p = K·mu_d_ref"):
        assert word in proc.stdout, f"{word!r} missing from:\n{proc.stdout}"
    proc = janssen("check", sd.column_velocity(tmp_path), "--json")
    names = [r["name"] for r in json.loads(proc.stdout)["parameters"]]
    assert names == ["K", "mu_d_ref", "b", "c_rh", "sigma_column"]
