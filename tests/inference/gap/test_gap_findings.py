"""What the gap report may claim, checked without sampling (issue 29, items 2–6).

Posterior draws are written by hand (a ``mu_differs`` fit's K, column law and
slider law, with a small scatter) so that the truth of each check is known:
where K(V) = p/µ_slider meets the static K, which RH each file is at, where a
friction level sits against its bound. Cost: well under a second each.
"""

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from janssen.inference.errors import UsageError
from janssen.inference.gap import compare, reference, sensitivity, study, verdict, wall
from janssen.models import PAPER
from janssen.models.priors import DEFAULT_PRIORS, Prior
from janssen.models.scenes import column_product

SLIDER_REF, B_SLIDER, K_STATIC = 0.09216, 0.027, 1.08
N_DRAWS = 2000


def _posterior(seed=0, **values):
    """Draws ``value + sd·z`` for ``name=(value, sd)``, one chain."""
    rng = np.random.default_rng(seed)
    return xr.Dataset({name: xr.DataArray((mean + sd * rng.standard_normal(N_DRAWS))[None, :],
                                          dims=("chain", "draw"))
                       for name, (mean, sd) in values.items()})


def _fit(posterior, *, column_v=(10, 20, 50, 100), column_rh=None, slider_v=(0.1, 1, 10, 100),
         slider_rh=None, priors=None, constants=PAPER):
    column = pd.DataFrame({"velocity_um_s": np.asarray(column_v, float)})
    slider = pd.DataFrame({"velocity_um_s": np.asarray(slider_v, float)})
    if column_rh is not None:
        column["rh_pct"] = np.resize(np.asarray(column_rh, float), len(column))
    if slider_rh is not None:
        slider["rh_pct"] = np.resize(np.asarray(slider_rh, float), len(slider))
    spec = SimpleNamespace(fixed={}, constants=constants, priors=priors or {},
                           observed={"obs_column": column, "obs_slider": slider})
    return SimpleNamespace(tree={"posterior": posterior}, spec=spec)


def _meets_at_1um_s():
    """A column law that meets the slider's at 1 µm/s (d = 0) with K = static K, and has
    its own b_col = 0.012: K(V) = p/µ_slider = 1.08 at 1 µm/s, ≈ 0.944 at 10 µm/s."""
    return _fit(_posterior(K=(K_STATIC, 0.01), mu_d_ref=(SLIDER_REF, 0.0005),
                           b_col=(0.012, 0.0003), mu_ref_slider=(SLIDER_REF, 0.0005),
                           b_slider=(B_SLIDER, 0.0003)))


GAP_DIFFS = {"shared_vs_best": {"elpd_diff": -40.0, "se": 6.0, "best": "mu_differs"},
             "K_moves_vs_mu_differs": {"elpd_diff": 0.5, "se": 1.0}}
DELTA_B = {"mean": 0.015, "sd": 0.002, "ci_low": 0.011, "ci_high": 0.019}


# ---------------------------------------------------------------------------
# item 2: a failed static-K check refutes a conjunction, and names no cause
# ---------------------------------------------------------------------------


def test_a_failed_static_K_check_refutes_one_wall_law_with_continuous_K_only():
    """K(V) meets the static K a decade below the slowest column velocity: the check at
    10 µm/s fails (K 0.944 against 1.08), but what it refutes is one wall law *with* K
    continuous to 10 µm/s; the label is not ``mu_differs`` and the findings say what
    stays undecided."""
    fit = _meets_at_1um_s()
    w, _ = wall.one_wall_law(fit, ci_prob=0.94, static_from_data=True)
    assert not w["static_K_consistent"] and w["z"] < -5, (w["difference"], w["z"])
    f = compare.decide(DELTA_B, GAP_DIFFS, w)
    assert f["overall"] == compare.REFUTED != "mu_differs", f["overall"]
    assert f["one_wall_law"]["refuted"] and not f["one_wall_law"]["static_K_consistent"]
    # DESIGN's keys kept beside the new ones.
    assert {"K_moves_by", "static_K_consistent"} <= set(f["one_wall_law"])
    assert {"status", "separable", "favoured"} <= set(f)
    assert "K continuous from rest to the slowest column velocity (10 µm/s)" in f["refuted"]
    assert f["undecided"].startswith("K or µ: cannot separate from force data"), f["undecided"]
    assert "a constant flowing K ≠ static K" in f["undecided"], f["undecided"]
    assert f["k_or_mu"] == "cannot separate"
    words = verdict.wall_sentence(w, f, 0.94)
    assert "Refuted: one wall law with K continuous from rest to the slowest flow" in words
    assert "Not decided, K or µ" in words and "differs from the slider's" not in words, words


def test_the_sensitivity_report_moves_the_static_tie_below_the_slowest_velocity():
    """The same draws, the static-K check repeated 1 and 2 decades below 10 µm/s: at
    1 µm/s, where the truth's K meets the static K, the check passes and the verdict is
    'cannot separate'; the report says the verdict depends on the tie."""
    fit = _meets_at_1um_s()
    w, _ = wall.one_wall_law(fit, ci_prob=0.94, static_from_data=True)
    f = compare.decide(DELTA_B, GAP_DIFFS, w)
    ties = sensitivity.tie_sensitivity(fit, f, (1.0, 2.0), 0.94)
    at_1, at_01 = ties["static_tie"]
    assert math.isclose(at_1["velocity_um_s"], 1.0) and math.isclose(at_01["velocity_um_s"], 0.1)
    assert at_1["static_K_consistent"] and abs(at_1["K"]["mean"] - K_STATIC) < 0.005, at_1
    assert at_1["verdict"] == "gap; cannot separate K and µ", at_1["verdict"]
    assert at_1["extrapolated"] == ["column"], at_1
    assert not at_01["static_K_consistent"], at_01  # K(0.1) = 1.08·0.0802/0.0652 ≈ 1.33
    assert ties["tie_changes_verdict"]
    words = verdict.sensitivity_sentence({"settings": {}, **ties})
    assert "at 1 µm/s (1 decade(s) lower) the check passes" in words, words
    assert "depends on where the dynamic and static K are tied" in words, words


def test_the_tie_is_not_evaluated_where_the_friction_reaches_zero():
    """Below ≈ 4·10⁻⁴ µm/s the slider's law 0.09216 + 0.027·log10 V is negative in every
    draw: no ratio p/µ_slider there."""
    fit = _meets_at_1um_s()
    t = wall.static_tie(fit, velocity_um_s=1e-4, ci_prob=0.94)
    assert not t["evaluated"] and "reaches 0" in t["why"], t


def test_study_cases_are_stated_in_the_models_kappa_and_meet_where_they_say():
    """K(V) = p/µ_slider of each case's truth: K_moves meets the static K at 10 µm/s and
    follows the model's K_dyn·(V/V_a)^κ with κ = KAPPA_CASE; K_meets_below meets it at
    1 µm/s, a decade below the slowest column velocity; K_flow_const is 0.48 everywhere."""
    v = np.array([1.0, 10.0, 31.6, 100.0])
    mu = SLIDER_REF + B_SLIDER * np.log10(v)
    k = {case: study.column_truth(case, v, np.full(v.size, 42.0)) / mu
         for case in ("K_moves", "K_meets_below", "K_flow_const")}
    model = column_product(K=K_STATIC, mu_ref=1.0, decades=0.0, kappa=study.KAPPA_CASE,
                           k_decades=np.log10(v / study.V_MEET))
    np.testing.assert_allclose(k["K_moves"], model, rtol=1e-12)
    assert math.isclose(k["K_moves"][1], K_STATIC) and abs(k["K_moves"][3] - 0.95) < 1e-3
    assert math.isclose(k["K_meets_below"][0], K_STATIC) and k["K_meets_below"][1] < 0.96
    np.testing.assert_allclose(k["K_flow_const"], study.K_FLOW, rtol=1e-12)
    assert {"K_meets_below", "K_flow_const"} <= set(study.CASES)
    assert study.CASES[:4] == ("no_gap", "K_moves", "mu_differs", "paper_like")  # seeds kept


# ---------------------------------------------------------------------------
# item 3: a width that follows the prior's is the prior's
# ---------------------------------------------------------------------------


def test_width_dependence_marks_a_width_that_follows_the_prior():
    """κ's sd 0.027 at the base, 0.040 and 0.014 under K_dyn prior sd ×3 and ×1/3 (the
    review's numbers): prior-driven; delta_b's within 5 %: not."""
    def setting(kappa_sd, db_sd):
        return {"kind": "prior width", "sd_ratio": {"delta_b": db_sd / 0.002,
                                                    "kappa": kappa_sd / 0.027,
                                                    "K_moves_vs_mu_differs": 1.0}}

    settings = {"K_sd_x3": setting(0.040, 0.0021), "K_sd_x1/3": setting(0.014, 0.0019),
                "anchor_slowest": {"kind": "anchor", "sd_ratio": {"kappa": 3.0}}}
    kappa_prior = DEFAULT_PRIORS["kappa"]
    dep = sensitivity.width_dependence(settings, {"kappa": kappa_prior},
                                       {"delta_b": {"sd": 0.002}, "kappa": {"sd": 0.027}})
    assert dep["kappa"]["prior_driven"] and dep["kappa"]["by"] == ["K_sd_x1/3", "K_sd_x3"]
    assert set(dep["kappa"]["sd_ratio"]) == {"K_sd_x3", "K_sd_x1/3"}  # anchors not widths
    assert not dep["delta_b"]["prior_driven"], dep["delta_b"]
    assert math.isclose(dep["kappa"]["posterior_over_prior_sd"],
                        0.027 / kappa_prior.args["sigma"])
    words = verdict.sensitivity_sentence({"settings": {}, "prior_dependence": dep})
    assert "Prior-driven widths" in words and "κ's sd ×1.48 under K_sd_x3" in words, words
    assert "Widths set by the data" in words and "delta_b's sd" in words, words


def test_prior_sd_of_a_truncated_normal_is_after_truncation():
    half = Prior("TruncatedNormal", {"mu": 0.0, "sigma": 1.0, "lower": 0.0})
    assert math.isclose(sensitivity.prior_sd(half), math.sqrt(1 - 2 / math.pi), rel_tol=1e-9)
    assert sensitivity.prior_sd(Prior("Normal", {"mu": 3.0, "sigma": 0.1})) == 0.1


# ---------------------------------------------------------------------------
# item 4: column and slider at different RH
# ---------------------------------------------------------------------------


def _no_gap_draws(**extra):
    return _posterior(K=(K_STATIC, 0.01), mu_d_ref=(SLIDER_REF, 0.0005),
                      b_col=(B_SLIDER, 0.0003), mu_ref_slider=(SLIDER_REF, 0.0005),
                      b_slider=(B_SLIDER, 0.0003), **extra)


def test_rh_mismatch_without_a_humidity_slope_is_reported():
    """Column at 42 %, slider at 40 %, no file over several RH: K(V) compares the two
    across 2 % RH, which the findings and a note give (≈ 4.5 % in K(V) at the bundled
    c_rh and µ_slider(10 µm/s) = 0.119)."""
    fit = _fit(_no_gap_draws(), column_rh=42.0, slider_rh=40.0)
    w, _ = wall.one_wall_law(fit, ci_prob=0.94, static_from_data=True)
    assert w["rh_mismatch_pct"] == 2.0 and w["rh_slope"] is None, w
    expected = 100 * wall.BUNDLED_C_RH * 2 / (SLIDER_REF + B_SLIDER)
    assert abs(w["rh_mismatch_in_K_pct"] - expected) < 0.02, w["rh_mismatch_in_K_pct"]
    f = compare.decide(DELTA_B, GAP_DIFFS, w)
    assert f["one_wall_law"]["rh_mismatch_pct"] == 2.0
    note = verdict.rh_mismatch_note(w)
    assert "2 % RH apart" in note and "about 4.5 % in K(V)" in note, note


def test_a_humidity_slope_carries_the_curves_to_one_rh():
    """The slider over 30–50 % holds c_rh_slider, which the gap laws give the column too:
    K(V) is evaluated at the column's RH (60 %) with both curves carried there, no
    mismatch; with the column's own c_rh only, at the slider's RH."""
    draws = _no_gap_draws(c_rh_slider=(0.0025, 0.0001))
    w, _ = wall.one_wall_law(_fit(draws, column_rh=60.0, slider_rh=[30, 40, 50, 40]),
                             ci_prob=0.94, static_from_data=True)
    assert (w["rh_pct"], w["rh_slope"], w["rh_mismatch_pct"]) == (60.0, "c_rh_slider", 0.0)
    assert verdict.rh_mismatch_note(w) is None
    own = _fit(_no_gap_draws(c_rh=(0.0025, 0.0001)), column_rh=[40, 50, 60, 70],
               slider_rh=45.0)
    assert wall.evaluation_rh(own) == (45.0, "c_rh", 0.0)


# ---------------------------------------------------------------------------
# item 5: the gap assumes the flowing K is the static K
# ---------------------------------------------------------------------------


def test_without_a_static_janssen_file_the_verdict_names_the_k_prior_it_rests_on():
    k_prior = DEFAULT_PRIORS["K"]
    fits = {"mu_differs": SimpleNamespace(summary={"K": {"mean": 1.08}}),
            "shared": SimpleNamespace(spec=SimpleNamespace(priors={"K": k_prior}))}
    assumes = verdict.gap_assumption(fits, ({"mean": 0.027}, {"mean": 0.012}), False)
    assert assumes["static_K_source"] == "prior" and assumes["K_prior"] == str(k_prior)
    assert abs(assumes["K_for_shared"] - 0.48) < 1e-12, assumes
    findings = {**compare.decide(DELTA_B, GAP_DIFFS), "gap_assumes": assumes}
    summary = {"mean": 0.02, "sd": 0.002, "ci_low": 0.016, "ci_high": 0.024}
    text = verdict.verdict_text((DELTA_B, summary, summary, summary, GAP_DIFFS, 0.94),
                                findings, "")
    assert text.startswith("There is a gap"), text
    assert ("assumes that the flowing column's K equals the paper's static K, given by K's "
            "prior TruncatedNormal(mu=1.08, sigma=0.05, lower=0)") in text, text
    assert "a flowing K near 0.48 would let the shared law fit" in text, text


# ---------------------------------------------------------------------------
# item 6: a V_ref where a friction level meets its bound is refused
# ---------------------------------------------------------------------------


def test_a_v_ref_where_the_slider_level_meets_its_bound_is_refused():
    """At V_ref = 10⁻⁴ µm/s the slider's law (zero near 3.9·10⁻⁴ µm/s) would need a
    negative level; the posterior piles on the bound 0: one line naming --set v_ref_um_s
    and where the law reaches 0. At V_ref = 1 µm/s the level is ~180 sd clear."""
    prior = {"mu_ref_slider": DEFAULT_PRIORS["mu_ref_slider"]}
    low = PAPER.with_values(v_ref_um_s=1e-4)
    piled = _posterior(mu_ref_slider=(0.001, 0.0008), b_slider=(0.0255, 0.0003))
    piled["mu_ref_slider"] = abs(piled["mu_ref_slider"])
    with pytest.raises(UsageError) as err:
        reference.check_reference({"K_moves": _fit(piled, priors=prior, constants=low)})
    message = str(err.value)
    assert "\n" not in message and message.startswith("--set v_ref_um_s=0.0001:"), message
    assert "mu_ref_slider" in message and "reaches 0 near" in message, message
    fine = _posterior(mu_ref_slider=(SLIDER_REF, 0.0005), b_slider=(B_SLIDER, 0.0003))
    reference.check_reference({"K_moves": _fit(fine, priors=prior)})  # no error


# ---------------------------------------------------------------------------
# issue 33: the study reads its designs through the one reader
# ---------------------------------------------------------------------------


def test_study_designs_are_read_by_the_one_reader(tmp_path):
    """The bundled designs rewritten as a European spreadsheet saves them (';', decimal
    commas, a UTF-8 BOM): the shared reader gives the same simulated files, which
    ``pandas.read_csv`` (one column named '\\ufeffheight_mm;velocity_um_s;rh_pct') could
    not."""
    designs = tmp_path / "designs"
    designs.mkdir()
    for path in study.design_folder().glob("*.csv"):
        frame = pd.read_csv(path)
        text = frame.to_csv(index=False, sep=";", decimal=",")
        (designs / path.name).write_text("\ufeff" + text, encoding="utf-8")
    (tmp_path / "european").mkdir()
    (tmp_path / "bundled").mkdir()
    ours = study.simulate_case("paper_like", tmp_path / "european", seed=3, designs=designs)
    bundled = study.simulate_case("paper_like", tmp_path / "bundled", seed=3)
    assert len(pd.read_csv(designs / "column_velocity_rh.csv").columns) == 1  # pandas misreads
    for a, b in zip(ours, bundled, strict=True):
        pd.testing.assert_frame_equal(pd.read_csv(a), pd.read_csv(b), check_dtype=False)
