"""Model adequacy (:mod:`janssen.inference.adequacy`): the checks and their calibration.

What these tests prove:

- each check's null distribution holds where it is exact (iid draws from the
  null: the false-alarm rate of the pure functions at α is ≈ α), and each
  check fires on the departure it is built for;
- on data simulated from the model (``janssen simulate`` with a bundled
  design) the misfit flag is rare: a 20-dataset study in the default suite
  (~1–2 min), 60 datasets per scene marked ``slow``;
- on data from another model it fires: a column with a constant force
  offset (residual trend), and the paper-slider record of ``data/real/``
  fitted as a granular column (residuals far above the event-to-event
  scatter); ``--strict`` then exits 3 and the footer says "model misfit".
"""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.paths import REPO
from janssen.inference import adequacy as ad
from janssen.inference.validation import adequacy_study as study
from scipy.stats import binom, norm

ALPHA = 0.05


def _real_record(name="spring_slider_k168_v1100.csv"):
    for folder in (REPO / "data" / "real", REPO.parent / "shared" / "real"):
        if (folder / name).exists():
            return folder / name
    pytest.skip(f"{name} not found in data/real/ or ../shared/real/")


def _max_alarms(n, rate=ALPHA, tail=0.01):
    """Largest count of alarms that a true rate ``rate`` exceeds with probability < tail."""
    return int(binom.ppf(1 - tail, n, rate))


# ---------------------------------------------------------------- pure functions


def test_loo_pit_with_one_draw_is_the_normal_cdf():
    """With every draw at the same (µ, σ) the LOO-PIT is Φ((y − µ)/σ) exactly."""
    y = np.array([-1.0, 0.0, 0.3, 2.5])
    loc = np.full((50, 4), 0.2)
    scale = np.full((50, 4), 0.7)
    expected = norm.cdf((y - 0.2) / 0.7)
    got = ad.loo_pit(y, loc, scale)
    assert np.allclose(got, expected, atol=1e-12), f"PIT {got} != Φ {expected}"


def test_loo_pit_ignores_draws_that_cannot_predict_a_row():
    y = np.array([0.0])
    loc = np.array([[0.0], [np.nan], [0.0]])
    scale = np.ones((3, 1))
    assert ad.loo_pit(y, loc, scale)[0] == pytest.approx(0.5)
    assert np.isnan(ad.loo_pit(y, np.full((3, 1), np.nan), scale)[0])


def test_loo_pit_is_uniform_for_a_conjugate_normal_model():
    """y_i ~ N(θ, 1), θ ~ posterior N(ȳ, 1/n): the LOO-PIT of data from that model
    passes the KS test at the rate the test promises (≤ α + binomial slack)."""
    rng = np.random.default_rng(3)
    n, trials, fails = 30, 200, 0
    for _ in range(trials):
        y = rng.normal(0.0, 1.0, n)
        theta = rng.normal(y.mean(), 1 / np.sqrt(n), 400)
        pit = ad.loo_pit(y, np.broadcast_to(theta[:, None], (400, n)), np.ones((400, n)))
        fails += ad.pit_uniformity(pit, alpha=ALPHA)["ok"] is False
    assert fails <= _max_alarms(trials), f"KS on LOO-PIT failed {fails}/{trials} under the model"


def test_pit_checks_fire_on_a_shift_and_on_an_outlier():
    rng = np.random.default_rng(0)
    u = rng.uniform(size=40)
    assert ad.pit_uniformity(u, alpha=ALPHA)["ok"] is True
    assert ad.pit_uniformity(u * 0.2, alpha=ALPHA)["ok"] is False
    with_outlier = np.append(u, 1e-7)
    check = ad.pit_outliers(with_outlier, alpha=ALPHA)
    assert check["ok"] is False and check["statistic"] == 1, check
    # One observation at u: the two-sided tail 2·min(u, 1 − u) is its p-value.
    assert ad.pit_outliers(np.array([0.01]), alpha=ALPHA)["p_value"] == pytest.approx(0.02)


def test_residual_structure_null_rate_and_power():
    rng = np.random.default_rng(1)
    x = np.repeat(np.arange(10.0), 2)
    groups = np.zeros(20)
    trials = 400
    fails = sum(ad.residual_structure(rng.standard_normal(20), x, groups,
                                      alpha=ALPHA)["ok"] is False for _ in range(trials))
    assert fails <= _max_alarms(trials), f"lag-1 test fired {fails}/{trials} on iid residuals"
    # A smooth miss (a force offset seen through log F) plus noise: a trend.
    trend = np.cos(np.linspace(0, np.pi, 20)) * 2 + 0.3 * rng.standard_normal(20)
    check = ad.residual_structure(trend, x, groups, alpha=ALPHA)
    assert check["ok"] is False, check
    # Two populations interleaved (push and pull rows of each height as one branch):
    # residuals that alternate, the lower tail.
    alternate = np.tile([1.0, -1.0], 10) + 0.3 * rng.standard_normal(20)
    check = ad.residual_structure(alternate, np.arange(20.0), groups, alpha=ALPHA)
    assert check["ok"] is False and check["statistic"] < 0, check
    assert "alternate" in check["note"], check["note"]
    assert ad.residual_structure(np.ones(3), np.arange(3.0), np.zeros(3),
                                 alpha=ALPHA)["ok"] is None


def test_replicate_noise_null_rate_and_power():
    rng = np.random.default_rng(2)
    rep = np.repeat(np.arange(8), 3)
    trials, fails = 400, 0
    for _ in range(trials):
        e = 0.01 * rng.standard_normal(24)
        fails += ad.replicate_noise(e, rep, 0.01, sigma_free=True, alpha=ALPHA)["ok"] is False
    assert fails <= _max_alarms(trials), f"noise check fired {fails}/{trials} under the model"
    # Group means 10× the replicate scatter (and σ inflated to cover them): fires.
    e = 0.1 * rng.standard_normal(8)[rep] + 0.01 * rng.standard_normal(24)
    check = ad.replicate_noise(e, rep, float(np.sqrt(np.mean(e**2))), sigma_free=True,
                               alpha=ALPHA)
    assert check["ok"] is False and check["statistic"] > 5, check
    # Stated per-row sds: residuals 5× them fire, residuals of their size do not.
    sd = np.full(24, 0.01)
    assert ad.replicate_noise(0.05 * rng.standard_normal(24), rep, sd, sigma_free=False,
                              alpha=ALPHA)["ok"] is False
    assert ad.replicate_noise(np.zeros(24), np.arange(24), 0.01, sigma_free=True,
                              alpha=ALPHA)["ok"] is None  # no replicates: not applicable


# ---------------------------------------------------------------- whole fits


def test_rows_past_the_transition_are_predicted_as_the_likelihood_predicts_them():
    """A slider's stick-slip row whose draws leave its loading no root (a loading that
    starts above F_N µs0, as 6 of the 110 cycles of the real k = 168 record read from
    ``janssen events``) is predicted as the likelihood predicts it, not left out: a NaN
    location made the residual and scatter checks inapplicable ("residuals not finite")
    and the verdict said the model fits. The likelihood's centre is the log strength at
    the row's observed stick time, log(F_N µs((F_max − F_min)/(kV))), on both sides."""
    import pandas as pd
    import xarray as xr
    from janssen.models import PAPER
    from janssen.models.stick import slider_continued_rows

    fmin = np.array([0.100, 0.104, 0.112, 0.106, 0.101, 0.103, 0.099, 0.105, 0.102, 0.104])
    frame = pd.DataFrame({"velocity_um_s": 1100.0, "force_min_N": fmin,
                          "force_max_N": fmin + 0.01, "stiffness_N_m": 168.0,
                          "normal_load_N": 0.3})
    mu0, beta = np.array([[0.355, 0.36, 0.365]]), np.array([[0.002, 0.003, 0.004]])
    posterior = xr.Dataset({"mu_s0_slider": (("chain", "draw"), mu0),
                            "beta_s_slider": (("chain", "draw"), beta),
                            "sigma_slider_stickslip": (("chain", "draw"), [[0.05] * 3])})
    spec = SimpleNamespace(observed={"obs_slider_stickslip": frame}, fixed={},
                           constants=PAPER, parameters=list(posterior.data_vars))
    loc = ad.block_predictions(spec, posterior)["obs_slider_stickslip"]["loc"]
    assert np.all(np.isfinite(loc)), f"{np.sum(~np.isfinite(loc))} locations not finite"
    _, regime = slider_continued_rows(1100.0, fmin, 0.3, mu0.T, beta.T, 168.0)
    assert np.any(regime != 0) and np.any(regime == 0), "want rows on both sides"
    t_obs = 0.01 / (168.0 * 1100.0 * 1e-6)
    np.testing.assert_allclose(loc, np.log(0.3 * (mu0.T + beta.T * np.log10(t_obs)))
                               * np.ones(len(fmin)), rtol=1e-14)
    report, _ = ad.assess(spec, posterior)
    inapplicable = {k: c["note"] for k, c in report["checks"].items() if c["ok"] is None}
    assert "residual_structure" not in inapplicable and "noise" not in inapplicable, \
        inapplicable


def test_a_column_file_without_its_direction_column_is_a_misfit(tmp_path):
    """The bundled push-and-pull column file with its direction column dropped: both
    branches fitted as ε = +1, residuals alternating between heights' push and pull
    rows (lag-1 r = −0.95). The residual check, one-sided before, said "no residual
    trend" and the verdict "model fits the data"."""
    import pandas as pd

    path = tmp_path / "no_direction.csv"
    pd.read_csv(REPO / "data" / "column_height_16um.csv")[["height_mm", "force_N"]].to_csv(
        path, index=False)
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "fit", str(path),
                           "--json", "--draws", "300", "--seed", "1"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)["adequacy"]
    structure = report["checks"]["residual_structure"]
    assert structure["ok"] is False and structure["statistic"] < -0.5, structure
    assert report["verdict"].startswith("model misfit") and "alternate" in report["verdict"], \
        report["verdict"]


def test_misfit_is_rare_on_data_simulated_from_the_column_model():
    """20 column datasets (bundled design, paper values, bundled noise), 200 draws each."""
    res = study.simulation_study("column", sims=20, draws=200, tune=200)
    bound = _max_alarms(20)
    print(f"\ncolumn: misfit flagged in {res['flagged']}/20 simulated datasets "
          f"(by check {res['by_check']}); assess {1e3 * res['adequacy_s']:.0f} ms a fit")
    assert res["flagged"] <= bound, (f"misfit flagged in {res['flagged']}/20 datasets from the "
                                     f"model (rate {res['rate']:.2f}); a 5 % rate gives ≤ {bound}")


@pytest.mark.slow
@pytest.mark.parametrize("scene", sorted(study.STUDY_SCENES))
def test_misfit_is_rare_on_data_simulated_from_each_scene(scene):
    sims = 60
    res = study.simulation_study(scene, sims=sims, seed=1)
    bound = _max_alarms(sims)
    print(f"\n{scene}: flagged {res['flagged']}/{sims} ({res['by_check']})")
    assert res["flagged"] <= bound, (f"{scene}: misfit flagged in {res['flagged']}/{sims} "
                                     f"datasets from the model; a 5 % rate gives ≤ {bound}")


def _fit(datasets):
    from janssen.inference.fitting import fit

    return fit(datasets, draws=300, tune=300, chains=2, seed=0, predictive=False)


def test_a_column_with_a_force_offset_is_a_misfit(tmp_path):
    """F + 0.05 N (≈10 % at H = 10 mm, 0.4 % at 150 mm): log F bends away from
    eq. (1), which no K·µ can absorb; the residuals trend with height."""
    ds = study.simulated_dataset("column", 7, tmp_path, offset_N=0.05)
    result = _fit([ds])
    adeq = result.adequacy
    print(f"\noffset column: {adeq['verdict']}  ({1e3 * result.timing['adequacy_s']:.0f} ms)")
    assert adeq["ok"] is False, adeq["verdict"]
    assert adeq["checks"]["residual_structure"]["ok"] is False, adeq["checks"]
    assert adeq["verdict"].startswith("model misfit:")
    # The same noise without the offset shows no trend (the overall flag's false-alarm
    # rate is the simulation study's business, not one dataset's).
    clean = _fit([study.simulated_dataset("column", 7, tmp_path)])
    structure = clean.adequacy["checks"]["residual_structure"]
    assert structure["ok"] is True, structure


def test_slider_record_fitted_as_a_column_is_a_misfit():
    """The paper-on-paper slider (k = 168 N/m, Colas et al. 2019) through the column's
    Janssen strength at 77 mm: the strength cannot come down to its 0.1 N forces, so
    the residuals dwarf the event-to-event scatter."""
    from janssen.inference.fitting import load_inputs

    result = _fit(load_inputs([_real_record()]))
    adeq = result.adequacy
    print(f"\nslider record as a column: {adeq['verdict']}; sampler ok: "
          f"{result.diagnostics['ok']}; assess {1e3 * result.timing['adequacy_s']:.0f} ms")
    assert adeq["ok"] is False, adeq["verdict"]
    noise = adeq["checks"]["noise"]
    if noise["ok"] is not None:  # needs ≥ 3 events from the detector
        assert noise["ok"] is False and noise["statistic"] > 10, noise
    assert "may not apply" in adeq["verdict"]


def test_cli_footer_json_and_strict_on_a_misfit(tmp_path):
    from janssen.data import path as data_path
    from janssen.inference.simulation import read_design, simulate

    design = read_design(data_path("designs/column_height_16um.csv"))
    _, truth, noise = study.STUDY_SCENES["column"]
    table = simulate("column", design, params=truth, noise_rel=noise, seed=3)
    table["force_N"] = table["force_N"].astype(float) + 0.05
    csv = tmp_path / "offset.csv"
    table.to_csv(csv, index=False)
    run = [sys.executable, "-m", "janssen.inference.cli", "fit", str(csv), "--draws", "300",
           "--tune", "300", "--seed", "1"]
    proc = subprocess.run([*run, "--strict"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 3, (proc.returncode, proc.stderr)
    lines = proc.stdout.splitlines()
    sampler = next(i for i, line in enumerate(lines) if line.startswith("diagnostics"))
    assert lines[sampler + 1].startswith("model misfit:"), lines[sampler:]
    assert "column model may not apply" in lines[sampler + 1]
    proc = subprocess.run([*run, "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr  # without --strict a misfit is reported, not fatal
    out = json.loads(proc.stdout)
    adeq = out["adequacy"]
    assert adeq["ok"] is False and set(adeq) == {"ok", "checks", "verdict"}
    for name, check in adeq["checks"].items():
        assert {"statistic", "threshold", "p_value", "ok", "note"} <= set(check), name
    assert out["diagnostics"]["ok"] in (True, False)  # the sampler's, kept apart
    assert "adequacy_s" in out["timing"]


def test_a_column_file_without_velocity_or_humidity_is_checked(tmp_path):
    # only the required columns and the direction: the fit assumes one velocity and one
    # humidity, and its adequacy is checked like the full file's (it used to report
    # "too few rows for any adequacy check": the velocity term looked the column up)
    import pandas as pd
    from janssen.data import path
    from janssen.inference.loading import load_datasets

    frame = pd.read_csv(path("column_height_16um.csv"))
    file = tmp_path / "column_required.csv"
    frame[["height_mm", "direction", "force_N"]].to_csv(file, index=False)
    adeq = _fit(load_datasets([file])).adequacy
    full = _fit(load_datasets([path("column_height_16um.csv")])).adequacy

    def applicable(report):
        return {k for k, c in report["checks"].items() if c["ok"] is not None}

    assert "not_checked" not in adeq, adeq["not_checked"]
    assert applicable(adeq) == applicable(full) and {"loo_pit", "residual_structure"} <= \
        applicable(adeq), (adeq["checks"], full["checks"])
    assert adeq["ok"] is True, adeq["verdict"]
