"""F_min as the paper has it: a fitted level observed with noise, and the humidity slope of βs.

What the model holds (no sampling, a second each): steady rows need no F_min,
``f_min_slope`` only over two stick-slip velocities, ``c_rh_beta_s`` only when the
stick-slip rows span RH, no noise scale for an F_min that never varies. The
recoveries (NUTS, 2 × 500 draws, ~60–90 s each on a loaded two-core machine) are
marked ``slow``: the slope recovered as zero on the bundled constant-F_min file and
as its value on sloped data, and the humidity slope of βs on the bundled RH file.
"""

import numpy as np
import pandas as pd
import pytest
from helpers import datasets as sd
from janssen.data import DATA_DIR
from janssen.inference.fitting import fit
from janssen.inference.loading import load_dataset, load_datasets
from janssen.inference.simulation import simulate
from janssen.models.scenes import build_model, held_parameters

DRAWS = dict(draws=500, tune=500, chains=2, seed=11)
#: Largest miss of a posterior mean from the truth, in posterior sds (as test_fit_recovery).
MAX_MISS_SD = 3.0
#: The bundled files' truth (data/make_data.sh).
TRUTH = {"K": 1.08, "mu_s0": 0.125, "beta_s": 0.018, "f_min": 6.92, "f_min_slope": 0.0,
         "sigma_f_min": 0.03}


def _miss(result, name, truth):
    s = result.summary[name]
    return (s["mean"] - truth) / s["sd"], s


def assert_recovered(result, truth):
    problems = []
    for name, value in truth.items():
        z, s = _miss(result, name, value)
        if abs(z) > MAX_MISS_SD:
            problems.append(f"{name}={value}: posterior {s['mean']:.5g} ± {s['sd']:.2g} "
                            f"(off by {z:+.1f} sd)")
    assert not problems, "; ".join(problems)
    assert result.diagnostics["divergences"] == 0, result.diagnostics


def _write(tmp_path, name, frame):
    return sd.write(tmp_path, name, frame)


# --------------------------------------------------------------------------- what is held


def test_steady_rows_need_no_force_min(tmp_path):
    """Stick-slip rows with F_min, steady rows with an empty one, and a file of steady
    rows without the column: all load, and the model holds the level."""
    mixed = pd.DataFrame({"velocity_um_s": [0.1, 1.0, 10.0, 20.0],
                          "force_min_N": [6.9, 6.95, np.nan, np.nan],
                          "force_max_N": [9.4, 8.2, np.nan, np.nan],
                          "regime": ["stick-slip", "stick-slip", "steady", "steady"]})
    names = held_parameters([load_dataset(_write(tmp_path, "mixed.csv", mixed))])
    assert {"f_min", "f_min_slope", "sigma_f_min", "beta_s"} <= set(names), names
    steady = mixed.iloc[2:].drop(columns="force_min_N")
    ds = load_dataset(_write(tmp_path, "steady.csv", steady))
    names = held_parameters([ds])
    assert "f_min" in names and "sigma_f_min" not in names and "f_min_slope" not in names, \
        names
    spec = build_model([ds])
    assert "steady_rows" in spec.observed and "obs_stickslip" not in spec.observed


def test_a_stick_slip_row_without_force_min_is_refused(tmp_path):
    frame = pd.DataFrame({"velocity_um_s": [0.1, 10.0], "force_max_N": [9.4, np.nan],
                          "regime": ["stick-slip", "steady"]})
    from janssen.inference.errors import InputError

    with pytest.raises(InputError, match="force_min_N.*stick-slip rows"):
        load_dataset(_write(tmp_path, "no_fmin.csv", frame))


def test_slope_needs_two_velocities_and_noise_needs_scatter(tmp_path):
    one_v = pd.DataFrame({"velocity_um_s": [0.1] * 3, "force_min_N": [6.9, 6.95, 6.88],
                          "force_max_N": [9.4, 9.3, 9.5]})
    names = held_parameters([load_dataset(_write(tmp_path, "one_v.csv", one_v))])
    assert "f_min" in names and "f_min_slope" not in names, names
    same = one_v.assign(velocity_um_s=[0.1, 1.0, 3.0], force_min_N=6.9,
                        force_max_N=[9.4, 8.2, 7.6])
    ds = load_dataset(_write(tmp_path, "same.csv", same))
    names = held_parameters([ds])
    assert not {"f_min", "f_min_slope", "sigma_f_min"} & set(names), names
    assert build_model([ds]).fixed == {"f_min": 6.9}, "one F_min: the level is that value"


def test_humidity_slope_of_beta_s_needs_stick_rows_over_rh():
    ds = load_dataset(DATA_DIR / "stickslip_humidity.csv")
    names = held_parameters([ds])
    assert {"beta_s", "c_rh_s", "c_rh_beta_s"} <= set(names), names
    assert "c_rh_beta_s" not in held_parameters([load_dataset(DATA_DIR / "stickslip.csv")])
    spec = build_model([ds])
    assert "c_rh_beta_s" in spec.parameters, spec.parameters
    assert "q_rh_beta_s" in {v.name for v in spec.model.free_RVs}, "not sampled as K·slope"


def test_level_prior_is_on_f_min_at_v_ref(tmp_path):
    """The sampled anchor level and the slope map to f_min at V_ref by a unit-Jacobian
    shift: the prior term, as a function of f_min, is the f_min prior's log density."""
    import pytensor
    from janssen.models.priors import DEFAULT_PRIORS
    from scipy import stats

    spec = build_model([load_dataset(DATA_DIR / "stickslip.csv")])
    m = spec.model
    term = pytensor.function([m["f_min_anchor"], m["f_min_slope"]], m["prior_f_min"])
    a = DEFAULT_PRIORS["f_min"].args
    ref = stats.truncnorm((a["lower"] - a["mu"]) / a["sigma"], np.inf, loc=a["mu"],
                          scale=a["sigma"])
    # V_ref = 1 µm/s: the anchor's decades are the mean log10 V of the stick-slip rows
    anchor_decades = float(np.mean(np.log10(spec.observed["obs_stickslip"]["velocity_um_s"])))
    for level, slope in ((6.9, 0.0), (6.5, 0.3), (2.0, -1.0)):
        got = float(term(level + slope * anchor_decades, slope))
        assert got == pytest.approx(ref.logpdf(level), abs=1e-9), (level, slope)


# --------------------------------------------------------------------------- recovery


@pytest.mark.slow
def test_f_min_slope_recovered_as_zero_on_constant_f_min():
    result = fit(load_datasets([DATA_DIR / "stickslip.csv"]), **DRAWS)
    assert_recovered(result, {"p_s0": TRUTH["K"] * TRUTH["mu_s0"], **{
        k: TRUTH[k] for k in ("beta_s", "f_min", "f_min_slope", "sigma_f_min")}})
    s = result.summary["f_min_slope"]
    assert s["ci_low"] < 0 < s["ci_high"], f"the slope's interval excludes 0: {s}"


@pytest.mark.slow
def test_f_min_slope_recovered_on_sloped_f_min(tmp_path):
    """F_min rising by 0.3 N per decade (0.01–3 µm/s, all stick-slip): the slope is
    recovered and its interval excludes zero."""
    design = pd.DataFrame({"velocity_um_s": np.repeat([0.01, 0.03, 0.1, 0.3, 1, 3], 2),
                           "height_mm": 77.0, "rh_pct": 45.0})
    truth = {**TRUTH, "f_min": 6.6, "f_min_slope": 0.3}
    params = {k: truth[k] for k in ("K", "mu_s0", "beta_s", "f_min", "f_min_slope",
                                    "sigma_f_min")}
    frame = simulate("stickslip", design, params=params, noise_rel=0.01, seed=3)
    assert frame["regime"].eq("stick-slip").all(), frame
    result = fit(load_datasets([_write(tmp_path, "sloped.csv", frame)]), **DRAWS)
    assert_recovered(result, {k: truth[k] for k in ("f_min", "f_min_slope", "beta_s")})
    assert result.summary["f_min_slope"]["ci_low"] > 0, result.summary["f_min_slope"]


@pytest.mark.slow
def test_humidity_slope_of_beta_s_recovered():
    """The bundled RH file: βs(RH) = 0.016 + 0.0004·(RH − 40); the slope is recovered
    and its interval excludes zero."""
    result = fit(load_datasets([DATA_DIR / "stickslip_humidity.csv"]), **DRAWS)
    assert_recovered(result, {"beta_s": 0.016, "c_rh_beta_s": 0.0004, "c_rh_s": 0.0,
                              "f_min": 6.92})
    assert result.summary["c_rh_beta_s"]["ci_low"] > 0, result.summary["c_rh_beta_s"]
