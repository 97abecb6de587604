"""``janssen fit`` and ``janssen check`` end to end, in subprocesses.

Plumbing tests use tiny budgets (100 draws); they check what a user sees:
the table, the JSON contract of DESIGN.md §6, the files under ``--out``,
exit codes, and that bad input leaves nothing behind.
"""

import json
import math
import subprocess
import sys

import pytest
from helpers import datasets as sd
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
    # mu_d: the column is at one velocity, so its level is µd there, not at V_ref;
    # mu_d_ref (the model's name) is kept for one version (README).
    assert set(result["parameters"]) == {"K", "mu_d_ref", "mu_d", "p", "sigma_column"}
    assert result["parameters"]["mu_d"] == result["parameters"]["mu_d_ref"]
    assert result["parameter_conditions"]["mu_d_ref"] == {
        "reads_as": "mu_d", "conditions": {"velocity_um_s": 16.0, "rh_pct": 42.0},
        "source": {"velocity_um_s": "data", "rh_pct": "data"}}
    # No --at: one set at the data's median conditions (here its only ones).
    [at] = result["at"]
    assert at["conditions"] == {"velocity_um_s": 16.0, "rh_pct": 42.0} and at["requested"] == {}
    assert at["mu_d"]["mean"] == pytest.approx(result["parameters"]["mu_d"]["mean"], rel=1e-12)
    for name, s in result["parameters"].items():
        assert set(s) == {"mean", "sd", "ci_low", "ci_high", "ess_bulk", "r_hat"}, name
        assert s["ci_low"] < s["mean"] < s["ci_high"], (name, s)
    assert set(result["diagnostics"]) == {"divergences", "max_r_hat", "min_ess_bulk", "ok",
                                          "tree_depth_saturated", "min_e_bfmi"}
    assert result["diagnostics"]["tree_depth_saturated"] == 0
    assert result["diagnostics"]["min_e_bfmi"] > 0.3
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
    # The level is shown as µd at the data's conditions, with the model's name beside it.
    assert "mu_d " in proc.stdout and "V = 16 µm/s, RH = 42 % (the data's)" in proc.stdout
    assert "(named mu_d_ref in --set, --prior)" in proc.stdout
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


AT = ["--at", "velocity_um_s=16,rh_pct=42", "--at", "velocity_um_s=100,rh_pct=42",
      "--at", "velocity_um_s=1000"]


@pytest.fixture(scope="module")
def at_fit(tmp_path_factory):
    out = tmp_path_factory.mktemp("at") / "fit"
    proc = janssen("fit", data_path("column_velocity_rh.csv"), *TINY, "--json", "--out", out,
                   *AT)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out, proc.stderr


def test_at_values_are_the_forward_model_over_the_posterior_draws(at_fit):
    """p and µd at each --at set against K·µd(V, RH) of models.friction, evaluated here on
    the draws of posterior.nc; the product terms are linear, so their posterior mean is
    also the forward model at the posterior mean of (p, q_b, q_rh)."""
    import numpy as np
    import xarray as xr
    from janssen.models import PAPER, mu_dynamic

    result, out, _ = at_fit
    post = xr.open_datatree(out / "posterior.nc")["posterior"]
    draws = {n: np.asarray(post[n]).ravel() for n in ("K", "mu_d_ref", "b", "c_rh", "p",
                                                      "q_b", "q_rh")}
    assert [e["requested"] for e in result["at"]] == [
        {"velocity_um_s": 16.0, "rh_pct": 42.0}, {"velocity_um_s": 100.0, "rh_pct": 42.0},
        {"velocity_um_s": 1000.0}]
    for entry in result["at"]:
        v, rh = entry["conditions"]["velocity_um_s"], entry["conditions"]["rh_pct"]
        mu = mu_dynamic(v, rh, mu_ref=draws["mu_d_ref"], b=draws["b"], c_rh=draws["c_rh"],
                        constants=PAPER)
        assert entry["mu_d"]["mean"] == pytest.approx(mu.mean(), rel=1e-12), entry
        assert entry["p"]["mean"] == pytest.approx((draws["K"] * mu).mean(), rel=1e-12)
        assert entry["p"]["sd"] == pytest.approx((draws["K"] * mu).std(ddof=1), rel=1e-9)
        d, d_rh = np.log10(v / PAPER.v_ref_um_s), rh - PAPER.rh_ref_pct
        at_mean = draws["p"].mean() + draws["q_b"].mean() * d + draws["q_rh"].mean() * d_rh
        assert entry["p"]["mean"] == pytest.approx(at_mean, rel=1e-9), entry


def test_at_recovers_the_simulated_p_at_16_and_100_um_s(at_fit):
    """The file was simulated at K = 1.08, µd = 0.11023 + 0.012 log10 V + 0.002663 (RH − 40):
    p(16 µm/s, 42 %) = 0.14041 (the paper's 0.140) and p(100 µm/s, 42 %) = 0.15071 (the
    paper's 0.146 is inconsistent with b = 0.012, data/README.md)."""
    result, _, _ = at_fit
    for entry, truth in zip(result["at"][:2], (1.08 * 0.130005, 1.08 * 0.139545), strict=True):
        p = entry["p"]
        assert p["ci_low"] <= truth <= p["ci_high"], (
            f"p at {entry['conditions']} = {p['mean']:.5f} ± {p['sd']:.5f}: the truth "
            f"{truth:.5f} is {(truth - p['mean']) / p['sd']:+.1f} sd away, outside "
            f"[{p['ci_low']:.5f}, {p['ci_high']:.5f}]")


def test_at_outside_the_data_is_noted_as_an_extrapolation(at_fit):
    result, _, stderr = at_fit
    assert result["at"][2]["conditions"] == {"velocity_um_s": 1000.0, "rh_pct": 57.5}
    assert "extrapolation" in result["at"][2]["notes"][0]
    assert "janssen: note: --at V = 1000 µm/s: velocity_um_s=1000 lies outside the data's " \
           "10–100 µm/s: an extrapolation" in stderr, stderr
    assert "notes" not in result["at"][0]
    # b and c_rh are held: the level is at the references and keeps its name.
    assert result["parameter_conditions"]["mu_d_ref"]["reads_as"] == "mu_d_ref"
    assert {"q_b", "q_rh"} <= set(result["parameters"])  # K·b and K·c_rh as rows


@pytest.mark.parametrize("at, needle", [
    ("speed=16", "unknown condition 'speed'"),
    ("velocity_um_s=16,velocity_um_s=20", "given twice"),
    ("rh_pct=wet", "not a number"),
    ("velocity_um_s=100", "holds no b (its data are at one velocity_um_s, 16)"),
])
def test_bad_at_is_one_line_exit_2_and_nothing_written(tmp_path, at, needle):
    out = tmp_path / "never"
    proc = janssen("fit", data_path("column_height_16um.csv"), "--at", at, "--out", out)
    assert needle in one_line_error(proc)
    assert not out.exists()


@pytest.mark.slow
def test_stickslip_report_has_alpha_local_and_v_c():
    """data/stickslip.csv, simulated at α = 0.072 with its transition at 4.39 µm/s (where a
    cycle of the 1 % strength scatter sticks with probability 1/2; both rows at 4 µm/s
    drew steady, data/README.md), F_min a constant level. V_c uses the fitted F_min(V)
    level; ~2–3 min on a loaded two-core machine."""
    proc = janssen("fit", data_path("stickslip.csv"), "--json", "--at", "stick_time_s=3000")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    derived = result["derived"]
    ratio = derived["alpha"]["mean"] / derived["alpha_local"]["mean"]
    assert 1.5 < ratio < 1.7, f"α / local exponent = {ratio:.3f}, DESIGN.md §1 says ≈ 1.6"
    v_c = derived["v_c_um_s"]
    assert v_c["label"] == "quasi-static extrapolation" and v_c["bracketed"] > 0.99, v_c
    assert "f_min" in result["parameters"] and "fitted level" in v_c["note"], v_c["note"]
    assert v_c["ci_low"] <= 4.39 <= v_c["ci_high"], (
        f"V_c = {v_c['mean']:.2f} ± {v_c['sd']:.2f} µm/s, 94 % [{v_c['ci_low']:.2f}, "
        f"{v_c['ci_high']:.2f}]: the simulated 4.39 is {(4.39 - v_c['mean']) / v_c['sd']:+.1f} "
        "sd away")
    [at] = result["at"]
    assert set(at) >= {"mu_s", "p_s"} and at["conditions"]["stick_time_s"] == 3000.0
    truth = 0.125 + 0.018 * math.log10(3000.0)
    assert at["mu_s"]["ci_low"] <= truth <= at["mu_s"]["ci_high"], (at["mu_s"], truth)
