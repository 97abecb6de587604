"""Recovery of known parameters from simulated data, for every scene and a joint fit.

Each test simulates a dataset at the paper's values (``helpers.datasets.TRUTH``)
with a fixed seed, fits it with NUTS (2 chains, 500 draws after 500 tuning
steps: a few seconds each on two cores), and checks that the posterior mean
lies within 3 posterior sds of the truth, with a message that gives the miss.
Where the data identify only the product K·µ, the product is checked and K
must keep its prior width.
"""

import math

import pytest
from helpers import datasets as sd
from janssen.inference.fitting import fit
from janssen.inference.loading import load_datasets
from janssen.models.priors import DEFAULT_PRIORS

DRAWS = dict(draws=500, tune=500, chains=2, seed=11)


#: Largest miss of a posterior mean from the truth, in posterior sds. With up to
#: seven parameters per fit, a 94 % interval for each would miss one in three
#: fits by chance; three sds keeps the family-wise false alarm rate near 2 %.
MAX_MISS_SD = 3.0


def assert_recovered(result, truth: dict):
    problems = []
    for name, value in truth.items():
        s = result.summary[name]
        miss = (s["mean"] - value) / s["sd"]
        if abs(miss) > MAX_MISS_SD:
            problems.append(f"{name}={value}: posterior {s['mean']:.5g} ± {s['sd']:.2g}, "
                            f"94% CI [{s['ci_low']:.5g}, {s['ci_high']:.5g}] "
                            f"(mean off by {miss:+.1f} sd)")
    assert not problems, "; ".join(problems)
    assert result.diagnostics["divergences"] == 0, result.diagnostics
    assert result.diagnostics["max_r_hat"] < 1.02, result.diagnostics


def truth_of(*names):
    return {n: sd.TRUTH[n] for n in names}


def test_column_recovers_the_product_and_K_keeps_its_prior(tmp_path):
    result = fit(load_datasets([sd.column_heights(tmp_path)]), **DRAWS)
    t = sd.TRUTH
    mu_16 = t["mu_d_ref"] + t["b"] * math.log10(16) + t["c_rh"] * 2.0  # at 16 µm/s, RH 42 %
    assert_recovered(result, {"p": t["K"] * mu_16})
    prior_sd = DEFAULT_PRIORS["K"].args["sigma"]
    ratio = result.summary["K"]["sd"] / prior_sd
    assert 0.8 < ratio < 1.2, f"K is not identified by a column alone, yet its sd " \
                              f"is {ratio:.2f}× the prior's"
    assert "b" not in result.summary and "c_rh" not in result.summary


def test_column_over_velocity_and_humidity_recovers_b_and_c_rh(tmp_path):
    result = fit(load_datasets([sd.column_velocity(tmp_path)]), **DRAWS)
    assert_recovered(result, truth_of("K", "mu_d_ref", "b", "c_rh"))


def test_slider_recovers_its_law(tmp_path):
    path = sd.slider(tmp_path, rh=(20.0, 40.0, 60.0))
    result = fit(load_datasets([path]), **DRAWS)
    assert_recovered(result, truth_of("mu_ref_slider", "b_slider", "c_rh_slider"))


def test_stickslip_recovers_aging_through_the_stick_time_solve(tmp_path):
    result = fit(load_datasets([sd.stickslip(tmp_path)]), **DRAWS)
    assert_recovered(result, {"p_s0": sd.TRUTH["K"] * sd.TRUTH["mu_s0"],
                              **truth_of("mu_s0", "beta_s")})
    mu_inv = result.tree["posterior"]["mu_s_inverted"]
    assert mu_inv.shape[-1] == 12, "one inverted µs per stick-slip row"


def test_tripod_and_static_janssen_identify_K(tmp_path):
    result = fit(load_datasets([sd.tripod(tmp_path), sd.static_janssen(tmp_path)]), **DRAWS)
    assert_recovered(result, truth_of("K", "mu_s_static"))
    prior_sd = DEFAULT_PRIORS["K"].args["sigma"]
    assert result.summary["K"]["sd"] < 0.6 * prior_sd, (
        f"K sd {result.summary['K']['sd']:.3g} should shrink below the prior's {prior_sd}")


def test_joint_fit_of_column_stickslip_and_static_data(tmp_path):
    paths = [sd.column_velocity(tmp_path), sd.stickslip(tmp_path), sd.tripod(tmp_path),
             sd.static_janssen(tmp_path)]
    result = fit(load_datasets(paths), **DRAWS)
    assert_recovered(result, truth_of("K", "mu_d_ref", "b", "c_rh", "mu_s0", "beta_s",
                                      "mu_s_static"))


@pytest.mark.slow
def test_joint_fit_full_budget(tmp_path):
    """The same joint fit at the default budget (1000 draws): ESS above 400 for all."""
    paths = [sd.column_velocity(tmp_path), sd.stickslip(tmp_path), sd.tripod(tmp_path),
             sd.static_janssen(tmp_path)]
    result = fit(load_datasets(paths), draws=1000, chains=2, seed=3)
    assert_recovered(result, truth_of("K", "mu_d_ref", "b", "mu_s0", "beta_s"))
    assert result.diagnostics["ok"], result.diagnostics
