"""The EIG estimators against closed forms, and at their edges.

A slider whose draws are exactly Gaussian (µ = µ_ref + b·log10 V + c·(RH − RH_ref),
noise σ·µ with σ fixed: the scene is linear-Gaussian but for the noise's slight
dependence on µ) has, for a candidate of R rows at x = (1, log10 V, ΔRH), the
rank-one update ``Σ' = Σ − Σxxᵀ Σ / (xᵀΣx + s²/R)``, ``s = σ·µ(x)``, and EIG about b
= ½ log(Σ_bb / Σ'_bb). The closed form is computed here with NumPy's covariance of
the draws (the prior of the next experiment is the draws; Σ itself differs from it
by the draws' sampling error, ~2 % per entry at M = 4000). ~3 s.
"""

import math

import numpy as np
import pytest
from janssen.inference.design import design_from_blocks
from janssen.inference.design.draws import Block
from janssen.inference.design.run import posterior_after

MEAN = np.array([0.092, 0.027, 0.0004])          # mu_ref_slider, b_slider, c_rh_slider
SD = np.array([0.002, 0.002, 0.0002])
CORR = np.array([[1.0, -0.3, 0.2], [-0.3, 1.0, 0.1], [0.2, 0.1, 1.0]])
COV = CORR * np.outer(SD, SD)
SIGMA = 0.03                                      # relative noise of µ, known
NAMES = ("mu_ref_slider", "b_slider", "c_rh_slider")


def gaussian_block(m=4000, seed=1):
    draws = np.random.default_rng(seed).multivariate_normal(MEAN, COV, size=m)
    values = {n: draws[:, i] for i, n in enumerate(NAMES)}
    values["sigma_slider"] = SIGMA
    ref = {"slider": {"velocity_um_s": 1.0, "rh_pct": 40.0}}
    return Block(values=values, reference=ref)


def closed_form_eig(cands, block, index=1):
    """½ log(Var_now/Var_after) of parameter ``index`` after the rank-one updates."""
    draws = np.stack([block.values[n] for n in NAMES], axis=1)
    cov0 = np.cov(draws, rowvar=False, ddof=0)
    mean = draws.mean(0)
    cov = cov0.copy()
    for c in cands:
        x = np.array([1.0, math.log10(c["velocity_um_s"]), c["rh_pct"] - 40.0])
        s2 = (SIGMA * (mean @ x)) ** 2 / c["repeats"]
        cx = cov @ x
        cov = cov - np.outer(cx, cx) / (x @ cx + s2)
    return 0.5 * math.log(cov0[index, index] / cov[index, index])


CANDIDATES = [{"scene": "slider", "velocity_um_s": 0.01, "rh_pct": 40.0, "repeats": 1},
              {"scene": "slider", "velocity_um_s": 100.0, "rh_pct": 70.0, "repeats": 3},
              {"scene": "slider", "velocity_um_s": 1.0, "rh_pct": 20.0, "repeats": 2},
              {"scene": "slider", "velocity_um_s": 0.005, "rh_pct": 10.0, "repeats": 4}]


def _agrees(got, se, want):
    return abs(got - want) <= max(2.0 * se, 0.05 * want)


def test_each_candidate_matches_the_rank_one_update():
    block = gaussian_block()
    result = design_from_blocks([block], CANDIDATES, target="b_slider", seed=3)
    for cand, row in zip(CANDIDATES, result.candidates, strict=True):
        want = closed_form_eig([cand], block)
        assert _agrees(row["eig"], row["eig_se"], want), \
            f"{cand}: EIG {row['eig']:.4f} ± {row['eig_se']:.4f}, closed form {want:.4f}"
        assert row["sd_now"] == pytest.approx(SD[1], rel=0.05)
        assert row["sd_expected"] == pytest.approx(SD[1] * math.exp(-want), rel=0.05)


def test_a_two_candidate_batch_matches_two_rank_one_updates():
    pair = [dict(CANDIDATES[0], cost_h=1.0), dict(CANDIDATES[1], cost_h=1.0)]
    block = gaussian_block()
    result = design_from_blocks([block], pair, target="b_slider", budget_h=2.0, seed=4)
    assert sorted(r["index"] for r in result.recommended) == [0, 1]
    want = closed_form_eig(pair, block)
    got, se = result.recommended[-1]["eig_total"], result.recommended[-1]["eig_total_se"]
    assert _agrees(got, se, want), f"batch EIG {got:.4f} ± {se:.4f}, closed form {want:.4f}"
    # the second pick's gain is what it adds given the first (about b alone it may be
    # more than alone: the first removes part of the nuisances' confounding)
    first, second = result.recommended
    want_second = want - closed_form_eig([pair[first["index"]]], block)
    assert abs(second["gain"] - want_second) <= max(2.0 * se, 0.05 * want), \
        f"second pick's gain {second['gain']:.4f}, closed form {want_second:.4f}"


def test_the_budget_and_the_order_of_picks():
    menu = [dict(c, cost_h=h) for c, h in zip(CANDIDATES, (1.0, 5.0, 0.5, 2.0), strict=True)]
    result = design_from_blocks([gaussian_block()], menu, target="b_slider", budget_h=3.0,
                                seed=5)
    assert sum(r["cost_h"] for r in result.recommended) <= 3.0
    ranks = sorted(result.candidates, key=lambda c: c["rank"])
    assert [c["eig_per_h"] for c in ranks] == sorted((c["eig_per_h"] for c in ranks),
                                                     reverse=True)


def test_a_measurement_that_sees_nothing_of_the_target_gains_nothing():
    # a tripod reads µs_static, fixed here: its likelihood is the same under every draw
    block = gaussian_block()
    block.values.update(mu_s_static=0.17, sigma_tilt=0.3)
    result = design_from_blocks([block], [{"scene": "tripod", "repeats": 5}],
                                target="b_slider", seed=6)
    assert abs(result.candidates[0]["eig"]) < 1e-3, result.candidates[0]


def test_a_measurement_too_sharp_for_the_draws_falls_back_to_the_gaussian_update():
    # σ = 1e-5: one row pins the law at that V; importance weights degenerate
    block = gaussian_block(m=1000)
    block.values["sigma_slider"] = 1e-5
    cand = {"scene": "slider", "velocity_um_s": 0.01, "rh_pct": 40.0, "repeats": 1}
    row = design_from_blocks([block], [cand], target="b_slider", seed=7).candidates[0]
    assert row["estimator"].startswith("linear-Gaussian"), row["estimator"]
    cov, x = COV, np.array([1.0, -2.0, 0.0])
    s2 = (1e-5 * (MEAN @ x)) ** 2
    want = 0.5 * math.log(cov[1, 1] / (cov[1, 1] - (cov @ x)[1] ** 2 / (x @ cov @ x + s2)))
    assert math.isfinite(row["eig"]) and row["eig"] == pytest.approx(want, rel=0.1), \
        f"{row['eig']:.3f} against {want:.3f}"


def test_a_target_the_fit_does_not_hold_is_refused():
    from janssen.inference.errors import UsageError

    with pytest.raises(UsageError, match="not a parameter"):
        design_from_blocks([gaussian_block()], CANDIDATES[:1], target="beta_s")


def test_measured_rows_reweight_the_draws_as_the_gaussian_update_does():
    block = gaussian_block(m=20000, seed=8)
    cand = {"scene": "slider", "velocity_um_s": 0.1, "rh_pct": 40.0, "repeats": 1}
    result = design_from_blocks([block], [cand], target="b_slider", seed=9, outer=50)
    x = np.array([1.0, -1.0, 0.0])
    mu = 0.066                    # measured µ: 0.3 sd of the prediction above its mean
    s2 = (SIGMA * (MEAN @ x)) ** 2
    gain = COV @ x / (x @ COV @ x + s2)
    want_mean = MEAN[1] + gain[1] * (mu - MEAN @ x)
    want_sd = math.sqrt(COV[1, 1] - gain[1] * (COV @ x)[1])
    got = posterior_after(result, cand, [mu])
    assert got["ess"] > 1000, got
    assert got["mean"] == pytest.approx(want_mean, abs=0.05 * want_sd), (got, want_mean)
    assert got["sd"] == pytest.approx(want_sd, rel=0.05), (got, want_sd)


def test_an_empty_menu_is_refused():
    from janssen.inference.errors import UsageError

    with pytest.raises(UsageError, match="no candidates"):
        design_from_blocks([gaussian_block()], [], target="b_slider")


def test_the_batch_stops_when_nothing_adds_more_than_its_error():
    block = gaussian_block()
    block.values.update(mu_s_static=0.17, sigma_tilt=0.3)
    menu = [dict(CANDIDATES[0], cost_h=1.0), {"scene": "tripod", "repeats": 5, "cost_h": 0.1},
            {"scene": "tripod", "repeats": 3, "cost_h": 0.1}]
    result = design_from_blocks([block], menu, target="b_slider", budget_h=100.0, seed=10)
    assert [r["index"] for r in result.recommended] == [0], result.recommended
