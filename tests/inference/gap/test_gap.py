"""The gap analysis: K or µ (``janssen gap``, DESIGN.md §4).

Simulated joint datasets whose truth is known (column + slider + tripod +
static Janssen, small designs, fixed seeds):

1. no gap: the column's wall friction is the slider's (same b);
2. a paper-sized gap made by K(V): column force with
   p = (K + κ·log10 V)·µ_slider(V), computed here with ``janssen_force``;
3. a paper-sized gap made by a column-specific b (K constant).

In (2) and (3) the gap must be found, and the verdict must not claim to
tell K from µ: the column sees only K·µ over one decade of V at one RH,
where (K + κd)(µ + b d) and K(µ + b_col d) are indistinguishable. The slow
test shows the rule is not hard-wired: over five decades at 0.1 % noise the
curvature of K(V)·µ(V) does separate them.

Cost: three run_gap calls of three NUTS fits each (400 draws, 2 chains), one
with a one-setting sensitivity (reweighted: no more fits), and one command line end
to end (five fits at 150 draws): about two minutes on two cores. The slow
test (``-m slow``) adds about a minute.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from janssen.inference import gap
from janssen.inference.cli import main
from janssen.inference.loading import load_datasets
from janssen.inference.simulation import simulate
from janssen.models import PAPER, janssen_force, log_janssen_force

#: Sampling budget of the recovery tests.
BUDGET = dict(draws=400, tune=400, chains=2)

K_TRUE, MU_S_STATIC = 1.08, 0.17
SLIDER = {"mu_ref_slider": 0.09216, "b_slider": 0.027, "c_rh_slider": 0.0}
#: κ that makes the column strengthen like the paper's b_col ≈ 0.012 over 10–100 µm/s.
KAPPA_TRUE = -0.085
COLUMN_V = np.repeat(np.logspace(1, 2, 6), 2)  # 10 … 100 µm/s, two runs each


# ---------------------------------------------------------------------------
# simulated datasets
# ---------------------------------------------------------------------------


def _write(folder, name, frame):
    path = folder / name
    frame.to_csv(path, index=False)
    return path


def _column_design(velocities=COLUMN_V):
    return pd.DataFrame({"height_mm": 77.0, "velocity_um_s": velocities, "rh_pct": 40.0})


def _slider_and_static(folder, *, seed):
    slider = simulate("slider", pd.DataFrame({"velocity_um_s": np.repeat(np.logspace(-1, 2, 8),
                                                                           2),
                                              "rh_pct": 40.0}),
                      params=SLIDER, noise_rel=0.03, seed=seed)
    tripod = simulate("static", pd.DataFrame({"trial": np.arange(1, 17)}),
                      params={"mu_s_static": MU_S_STATIC}, noise_rel=0.03, seed=seed + 1)
    static = simulate("static", pd.DataFrame({"height_mm": np.linspace(20, 300, 10),
                                              "friction": "static"}),
                      params={"K": K_TRUE, "mu_s_static": MU_S_STATIC}, noise_rel=0.005,
                      seed=seed + 2)
    return [_write(folder, "slider.csv", slider), _write(folder, "tripod.csv", tripod),
            _write(folder, "static_janssen.csv", static)]


def _column_own_law(folder, *, b, mu_d_ref, seed, velocities=COLUMN_V, noise=0.005):
    """Column with K constant and its own friction law µ_ref + b·log10 V."""
    frame = simulate("column", _column_design(velocities),
                     params={"K": K_TRUE, "mu_d_ref": mu_d_ref, "b": b, "c_rh": 0.0},
                     noise_rel=noise, seed=seed)
    return _write(folder, "column.csv", frame)


def k_of_v_product(velocity_um_s, kappa=KAPPA_TRUE):
    """The truth of scenario (2): p = (K + κ·log10 V)·µ_slider(V)."""
    d = np.log10(velocity_um_s)
    return (K_TRUE + kappa * d) * (SLIDER["mu_ref_slider"] + SLIDER["b_slider"] * d)


def _column_k_of_v(folder, *, seed, velocities=COLUMN_V, noise=0.005):
    design = _column_design(velocities)
    force = janssen_force(design["height_mm"].to_numpy() * 1e-3,
                          p=k_of_v_product(design["velocity_um_s"].to_numpy()))
    z = np.random.default_rng(seed).standard_normal(len(design))
    return _write(folder, "column.csv", design.assign(force_N=force * np.exp(noise * z)))


def effective_b_col(velocities, p):
    """b_col of the paper's definition: the slope of p/K on log10 V, K constant."""
    return float(np.polyfit(np.log10(velocities), np.asarray(p) / K_TRUE, 1)[0])


SCENARIOS = {
    # name: (column maker, truth of delta_b, truth of κ or None)
    "no_gap": (lambda f, s: _column_own_law(f, b=0.027, mu_d_ref=0.09216, seed=s), 0.0, 0.0),
    "K_of_V": (lambda f, s: _column_k_of_v(f, seed=s),
               SLIDER["b_slider"] - effective_b_col(COLUMN_V, k_of_v_product(COLUMN_V)),
               KAPPA_TRUE),
    "b_col": (lambda f, s: _column_own_law(f, b=0.012, mu_d_ref=0.11023, seed=s), 0.015, None),
    # The column's own law, its level 0.03 (≈ 25 %) above the slider's at 10 µm/s.
    "level": (lambda f, s: _column_own_law(f, b=0.012, mu_d_ref=0.14, seed=s), 0.015, None),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """``{scenario: [column, slider, tripod, static_janssen]}`` paths."""
    out = {}
    for i, (name, (make_column, _, _)) in enumerate(SCENARIOS.items()):
        folder = tmp_path_factory.mktemp(name)
        out[name] = [make_column(folder, 100 + 10 * i), *_slider_and_static(folder,
                                                                             seed=200 + 10 * i)]
    return out


def _scenario(name):
    """The xdist group of the tests that read ``results(name)``: one worker runs that
    scenario's study once (tests/conftest.py groups the rest by module fixture)."""
    return pytest.mark.xdist_group(f"gap-{name}")


@pytest.fixture(scope="module")
def results(files):
    """run_gap of each scenario (b_col with the K prior-width settings, reweighted)."""
    cache = {}

    def get(name):
        if name not in cache:
            sens = (("K", 3.0), ("K", 1 / 3)) if name == "b_col" else ()
            cache[name] = gap.run_gap(load_datasets(files[name]), seed=7, sensitivity=sens,
                                      **BUDGET)
        return cache[name]

    return get


def _recovered(summary, truth, what, n_sd=3.0):
    miss = (summary["mean"] - truth) / summary["sd"]
    assert abs(miss) < n_sd, (f"{what}: truth {truth:.4f}, posterior {summary['mean']:.4f} ± "
                              f"{summary['sd']:.4f}, off by {miss:+.1f} sd")


# ---------------------------------------------------------------------------
# recovery and verdicts
# ---------------------------------------------------------------------------


@_scenario("no_gap")
def test_no_gap_when_the_column_strengthens_like_the_slider(results):
    r = results("no_gap")
    db = r.delta_b
    assert db["ci_low"] <= 0.0 <= db["ci_high"], (
        f"delta_b truth 0 not in its interval [{db['ci_low']:.4f}, {db['ci_high']:.4f}] "
        f"(mean {db['mean']:.4f}, {db['mean'] / db['sd']:+.1f} sd)")
    assert r.findings["status"] == "no gap", (r.findings, r.differences)
    assert r.verdict.startswith("No gap"), r.verdict
    assert all(r.fits[law].diagnostics["divergences"] == 0 for law in ("shared", "mu_differs")), \
        {law: f.diagnostics for law, f in r.fits.items()}


@pytest.mark.parametrize("name", [pytest.param(n, marks=_scenario(n))
                                  for n in ("no_gap", "b_col")])
def test_K_moves_samples_without_divergences(results, name):
    """K_moves samples the product and the log-slope at the anchor (what the column
    identifies) with K_dyn: no ridge left for NUTS (the (K_dyn, µ, κ) version had 37
    divergences on the bundled files)."""
    d = results(name).fits["K_moves"].diagnostics
    # R-hat below 1.02 (not the report's 1.01): 2 × 400 draws, b_col measured 1.011.
    assert d["divergences"] == 0 and d["max_r_hat"] < 1.02 and d["min_ess_bulk"] > 200, d


@pytest.mark.parametrize("name", [pytest.param(n, marks=_scenario(n))
                                  for n in ("K_of_V", "b_col")])
def test_a_paper_sized_gap_is_found_but_K_and_mu_are_not_told_apart(results, name):
    r = results(name)
    _, db_true, kappa_true = SCENARIOS[name]
    _recovered(r.delta_b, db_true, f"delta_b ({name})")
    assert r.delta_b["ci_low"] > 0, f"{name}: delta_b interval reaches 0: {r.delta_b}"
    assert r.findings["status"] == "gap", (r.findings, r.differences)
    assert r.loo["shared"]["weight"] < 0.05, r.loo
    assert not r.findings["separable"], (
        f"{name}: verdict claims to tell K from µ on data that cannot: {r.differences}")
    assert "the data cannot separate these" in r.verdict, r.verdict
    assert r.verdict.startswith("There is a gap"), r.verdict


@_scenario("K_of_V")
def test_one_wall_law_recovers_K_of_V_with_its_band(results):
    """Data made by K(V) = 1.08 + κ·log10 V under one wall law: K(V) = p/µ_slider holds
    the truth at every column velocity inside its band, moves by κ per decade, and its
    difference from the static K at the slowest velocity (10 µm/s) is the truth's κ·1."""
    w = results("K_of_V").one_wall_law
    for k in w["K"]:
        truth = K_TRUE + KAPPA_TRUE * math.log10(k["velocity_um_s"])
        assert k["ci_low"] <= truth <= k["ci_high"], (
            f"K({k['velocity_um_s']:g}) truth {truth:.4f} not in [{k['ci_low']:.4f}, "
            f"{k['ci_high']:.4f}]")
    _recovered(w["K_moves_by"], KAPPA_TRUE, "K_moves_by (one wall law)")
    assert w["moves"], w["K_moves_by"]
    d = w["difference"]
    _recovered(d, KAPPA_TRUE * 1.0, "K(10 µm/s) − K_static")


@_scenario("level")
def test_static_K_check_fails_when_the_column_level_differs(results):
    """K constant, column friction level 25 % above the slider's: p/µ_slider at 10 µm/s is
    ≈ 1.08·0.152/0.119 ≈ 1.38, far from the static 1.08: the check fails. It refutes one
    wall law with K continuous to 10 µm/s, not the wall law alone (a constant flowing K of
    1.38 would give the same forces): the label names no cause."""
    from janssen.inference.gap.compare import REFUTED

    r = results("level")
    w = r.findings["one_wall_law"]
    assert not w["static_K_consistent"] and w["refuted"], w
    assert w["z"] > 5, f"z = {w['z']:.1f}, expected a far miss"
    assert r.findings["overall"] == REFUTED, r.findings
    assert "K or µ: cannot separate" in r.findings["undecided"], r.findings
    assert "The static-K check fails" in r.verdict, r.verdict
    assert "Refuted: one wall law with K continuous" in r.verdict, r.verdict


def test_static_K_check_passes_when_K_meets_it_and_cannot_separate(tmp_path):
    """K(V) meets the static K at the slowest column velocity (the study's K_moves case):
    the check passes and the honest verdict is 'cannot separate'."""
    from janssen.inference.gap.study import simulate_case

    r = gap.run_gap(load_datasets(simulate_case("K_moves", tmp_path, seed=3)), seed=5,
                    sensitivity=(), anchors=(), **BUDGET)
    w = r.findings["one_wall_law"]
    assert w["static_K_consistent"], w
    assert w["K_moves_by"]["ci_high"] < 0, w
    assert r.findings["overall"] == "cannot separate", r.findings
    assert "Force data cannot split those" in r.verdict, r.verdict


@_scenario("K_of_V")
def test_verdict_does_not_depend_on_v_ref(files, results):
    """V_ref over five decades (1e-3 … 1e2 µm/s): the formulation's Δelpd = elpd(K_moves) −
    elpd(mu_differs) moves by less than a quarter of its se, measured on the same draws
    reweighted to the new V_ref (:mod:`janssen.inference.gap.invariance`). Refits give the
    same verdict at 1e-2 and 1e2 µm/s; at 1e-3 µm/s the refit is refused: the shared law's
    column level (the slider's b carried from 10 µm/s) reaches 0 near 7·10⁻⁴ µm/s, its
    level at V_ref was 0.004 ± 0.003, cut by its positivity bound (the verdict had come out
    the same there, on a truncated posterior). A refit's Δelpd also carries the LOO's Monte
    Carlo noise (three seeds at one V_ref: −0.17, +1.25, −0.06 at se ≈ 0.6), which is
    printed, not asserted."""
    from janssen.inference.errors import UsageError
    from janssen.inference.gap import invariance

    base = results("K_of_V")
    km, mu = base.fits["K_moves"], base.fits["mu_differs"]
    se = base.differences["K_moves_vs_mu_differs"]["se"]
    for v_ref in (1e-3, 1e2):
        s = invariance.delta_elpd_shift(
            km, mu, w_k_moves=invariance.v_ref_log_weights(km, "K_moves", v_ref),
            w_mu_differs=invariance.v_ref_log_weights(mu, "mu_differs", v_ref), se=se)
        assert abs(s["shift_se"]) < 0.25, f"V_ref = {v_ref:g}: Δelpd moved by {s}"
    with pytest.raises(UsageError, match=r"v_ref_um_s=0\.001: the column friction at V_ref "
                                         r"\(mu_d_ref, shared\)"):
        gap.run_gap(load_datasets(files["K_of_V"]), seed=7, sensitivity=(), anchors=(),
                    constants=PAPER.with_values(v_ref_um_s=1e-3), **BUDGET)
    for v_ref in (1e-2, 1e2):
        r = gap.run_gap(load_datasets(files["K_of_V"]), seed=7, sensitivity=(), anchors=(),
                        constants=PAPER.with_values(v_ref_um_s=v_ref), **BUDGET)
        assert r.findings["overall"] == base.findings["overall"], (v_ref, r.findings,
                                                                   base.findings)
        d = r.differences["K_moves_vs_mu_differs"]["elpd_diff"]
        print(f"V_ref = {v_ref:g} refit: Δelpd {d:+.2f} against "
              f"{base.differences['K_moves_vs_mu_differs']['elpd_diff']:+.2f} ± {se:.2f}")


def test_k_prior_rule_counts_the_static_K_once(files):
    """With a static Janssen file the default K prior is the weak one; without, the paper's."""
    from janssen.models.priors import DEFAULT_PRIORS, K_WEAK_PRIOR
    from janssen.models.scenes import build_model

    column, slider, tripod, static = files["b_col"]
    with_static = build_model(load_datasets([column, slider, tripod, static]),
                              column_law="K_moves")
    assert with_static.priors["K"] == K_WEAK_PRIOR == with_static.priors["K_dyn"]
    assert K_WEAK_PRIOR.args["sigma"] >= 0.5
    without = build_model(load_datasets([column, slider, tripod]), column_law="mu_differs")
    assert without.priors["K"] == DEFAULT_PRIORS["K"], without.priors["K"]
    assert DEFAULT_PRIORS["K"].args == {"mu": 1.08, "sigma": 0.05, "lower": 0.0}


def test_check_says_which_K_prior_applied(files, capsys):
    column, _, tripod, static = map(str, files["b_col"])
    assert main(["check", column, static, tripod]) == 0
    assert "K prior: weak TruncatedNormal(mu=1, sigma=0.5" in capsys.readouterr().out
    assert main(["check", column, tripod]) == 0
    assert "K prior: the paper's TruncatedNormal(mu=1.08, sigma=0.05" in capsys.readouterr().out


def test_small_confusion_matrix():
    """One dataset per case, a small budget: the cases the static-K check can tell apart
    come out right; K_moves (which a slope-only µ difference mimics) is not refuted. A
    column level of its own, a K that meets the static K a decade below the slowest
    column velocity and a constant flowing K of 0.48 all fail the check and all get the
    one label that names no cause. The full study is the slow test below and the
    README's table."""
    from janssen.inference.gap.compare import REFUTED
    from janssen.inference.gap.study import confusion_matrix

    cases = ("no_gap", "K_moves", "mu_differs", "K_meets_below", "K_flow_const")
    counts, runs = confusion_matrix(1, cases=cases, seed=1, draws=300, tune=300, chains=2)
    assert counts.loc["no_gap", "no gap"] == 1, runs
    assert counts.loc["K_moves", REFUTED] == 0, runs
    for case in ("mu_differs", "K_meets_below", "K_flow_const"):
        assert counts.loc[case, REFUTED] == 1, runs
    assert "mu_differs" not in set(counts.loc[["K_meets_below", "K_flow_const"]]
                                   .idxmax(axis=1)), runs
    assert counts.to_numpy().sum() == 5 and counts["failed"].sum() == 0, runs


@pytest.mark.slow
def test_confusion_matrix_full():
    """Ten datasets per case, the README's error rates (the laws compiled once, for the
    first dataset: 40 datasets of the first four cases took 20 minutes on a two-core
    machine at load 6–9; six cases, 60 datasets, about half as long again)."""
    from janssen.inference.gap.compare import REFUTED
    from janssen.inference.gap.study import confusion_matrix

    counts, runs = confusion_matrix(10, seed=100, draws=500, tune=300, chains=2)
    print(counts.to_string())
    assert counts.loc["no_gap", "no gap"] >= 8, counts
    for case in ("mu_differs", "K_meets_below", "K_flow_const"):
        assert counts.loc[case, REFUTED] >= 9, counts
    assert counts.loc["K_moves", REFUTED] <= 2, counts


@_scenario("b_col")
def test_sensitivity_reports_the_shift_and_the_verdict(results):
    r = results("b_col")
    sens = r.sensitivity
    assert set(sens["settings"]) == {"K_sd_x3", "K_sd_x1/3", "anchor_slowest",
                                     "anchor_fastest"}, sens
    s = sens["settings"]["K_sd_x3"]
    # Every law holding K is evaluated under the wider prior, by reweighting where PSIS
    # allows, else a refit that says why. For a prior the static data dominate the
    # weights' k̂ allows every law; a LOO row under the weights may still cross good_k
    # (it depends on the draws: with PyMC's sampler none did at this seed, with ours
    # one row of K_moves does), and then that law alone is refitted.
    assert set(s["refit"]) | set(s["reweighted"]) == set(gap.GAP_LAWS), sens
    assert all(k <= 0.7 for k in s["weights_k_hat"].values()), s["weights_k_hat"]
    assert len(s["reweighted"]) >= 2, (s["weights_k_hat"], s["refit_why"])
    assert set(s["refit_why"]) == set(s["refit"]) and all(
        "LOO row" in why for why in s["refit_why"].values()), s["refit_why"]
    assert "sigma=1.5" in s["prior"], s["prior"]
    # Tripod + static Janssen pin K far tighter than its prior: a wider prior moves nothing.
    assert abs(s["shift_sd"]["delta_b"]) < 1 and abs(s["shift_sd"]["kappa"]) < 1, s["shift_sd"]
    assert s["verdict"] == sens["base_verdict"] and sens["stable"], sens
    assert "Sensitivity: the verdict is the same" in r.verdict, r.verdict
    # Widths beside the means. The K settings scale K_dyn's prior too (sd 0.5 → 0.17):
    # under K_moves the column fixes the product and its log-slope at the anchor only, so
    # κ's width follows K_dyn's prior; delta_b's is the data's (K pinned by the static
    # data). The same settings refitted (reweight=False) at this seed and budget: κ's sd
    # ×0.58 under K sd ×1/3 (reweighted ×0.60), ×1.00 under ×3 (reweighted ×1.10);
    # delta_b's ×1.01 and ×0.94 (reweighted ×1.00 and ×1.00).
    from janssen.inference.gap.sensitivity import PRIOR_DRIVEN_RATIO

    narrow = sens["settings"]["K_sd_x1/3"]["sd_ratio"]
    assert set(narrow) == set(s["sd_ratio"]) == {"delta_b", "kappa", "K_moves_vs_mu_differs"}
    assert narrow["kappa"] < 1 / PRIOR_DRIVEN_RATIO, f"κ's sd ×{narrow['kappa']:.2f} under ×1/3"
    for ratio in (narrow, s["sd_ratio"]):
        assert abs(math.log(ratio["delta_b"])) < math.log(PRIOR_DRIVEN_RATIO), ratio
    dep = sens["prior_dependence"]
    assert dep["kappa"]["prior_driven"] and dep["kappa"]["by"] == ["K_sd_x1/3"], dep
    assert not dep["delta_b"]["prior_driven"], dep
    assert "Prior-driven widths" in r.verdict and "κ's sd" in r.verdict, r.verdict
    # K(V)'s prior moved to the slowest / fastest column velocity: K_moves alone changed,
    # the verdict kept.
    for key in ("anchor_slowest", "anchor_fastest"):
        a = sens["settings"][key]
        assert a["refit"] + a["reweighted"] == ["K_moves"], a
        assert a["verdict"] == sens["base_verdict"], a


@_scenario("b_col")
@pytest.mark.slow
def test_reweighted_sensitivity_agrees_with_refits(results, files):
    """The same settings refitted (``reweight=False``, the compiled laws of the b_col run:
    six K refits and two anchor refits, ~100 s): Δelpd(K_moves − mu_differs) within one
    se of the reweighted one, κ and delta_b within half a posterior sd, the same verdict.
    One se because a refit's Δelpd carries the LOO's Monte Carlo noise (three seeds at one
    anchor: −0.17, +1.25, −0.06 at se 0.6–1.7; here −0.30 refitted against −0.80
    reweighted at se 0.70), which the reweighted one, on the base draws, does not. On the
    bundled files: −0.78 against −0.80 refitted for K sd × 3, −1.52 against −1.62 for
    × 1/3 (README)."""
    r = results("b_col")
    refit = gap.run_gap(load_datasets(files["b_col"]), seed=7,
                        sensitivity=(("K", 3.0), ("K", 1 / 3)), compiled=r.compiled,
                        reweight=False, **BUDGET)
    se = r.differences["K_moves_vs_mu_differs"]["se"]
    for key, a in r.sensitivity["settings"].items():
        b = refit.sensitivity["settings"][key]
        assert b["reweighted"] == [] and b["refit"], b
        da = a["differences"]["K_moves_vs_mu_differs"]["elpd_diff"]
        db = b["differences"]["K_moves_vs_mu_differs"]["elpd_diff"]
        assert abs(da - db) < se, (f"{key}: Δelpd reweighted {da:+.2f}, refit {db:+.2f}, "
                                   f"se {se:.2f}")
        for q in ("kappa", "delta_b"):
            miss = (a[q]["mean"] - b[q]["mean"]) / b[q]["sd"] if b[q]["sd"] else 0.0
            assert abs(miss) < 0.5, f"{key}: {q} reweighted − refit = {miss:+.2f} sd"
        assert a["verdict"] == b["verdict"], (key, a["verdict"], b["verdict"])


@_scenario("b_col")
def test_anchor_moves_delta_elpd_by_less_than_a_quarter_se(results):
    """K(V)'s anchor moved to the slowest and to the fastest column velocity (and a decade
    beyond each): with the power law K_dyn·(V/V_a)^κ the family is unchanged and only the
    wide K_dyn and level priors are read at moved points, so Δelpd(K_moves − mu_differs),
    on the same draws reweighted, moves by less than ¼ se (1 se a decade beyond the data,
    see below). The refits' shifts (the sensitivity report) add LOO noise and are
    printed."""
    from janssen.inference.gap import invariance

    r = results("b_col")
    km, mu = r.fits["K_moves"], r.fits["mu_differs"]
    se = r.differences["K_moves_vs_mu_differs"]["se"]
    v = km.spec.observed["obs_column"]["velocity_um_s"]
    # At the data's ends ¼ se. A decade beyond them the weights lean on the draws' tails
    # (10^(κΔ), the priors far out), and at this budget (2 × 400 draws) the estimate's
    # own Monte Carlo noise reaches ~0.6 se (seeds 7–9: 0.27–0.61 with our NUTS, up to
    # 0.22 with PyMC's); it converges to the invariance: at 2 × 4000 draws, seed 7,
    # every shift is within 0.03 se. There the bound is 1 se.
    for a, bound in ((math.log10(v.min()), 0.25), (math.log10(v.max()), 0.25),
                     (math.log10(v.min()) - 1, 1.0), (math.log10(v.max()) + 1, 1.0)):
        s = invariance.delta_elpd_shift(km, mu, w_k_moves=invariance.anchor_log_weights(km, a),
                                        w_mu_differs=None, se=se)
        assert abs(s["shift_se"]) < bound, f"anchor at 10^{a:g} µm/s: Δelpd moved by {s}"
    for key in ("anchor_slowest", "anchor_fastest"):
        print(key, "refit:", r.sensitivity["settings"][key]["shift_sd"])


@_scenario("b_col")
def test_loo_is_on_the_joint_pointwise_log_likelihood(results, files):
    r = results("b_col")
    tree = r.fits["mu_differs"].tree
    joint = gap.joint_log_likelihood(tree)["log_likelihood"]["joint"]
    n_rows = sum(len(pd.read_csv(p)) for p in files["b_col"])
    assert joint.sizes["observation"] == n_rows == r.loo["mu_differs"]["n_observations"]
    ll = tree["log_likelihood"]
    np.testing.assert_allclose(joint.sum("observation"),
                               sum(ll[v].sum([d for d in ll[v].dims
                                              if d not in ("chain", "draw")])
                                   for v in ll.data_vars), rtol=1e-12)
    weights = [r.loo[law]["weight"] for law in gap.GAP_LAWS]
    assert math.isclose(sum(weights), 1.0, abs_tol=1e-6), weights
    for info in r.loo.values():
        assert info["max_pareto_k"] <= info["max_pareto_k_psis"] + 1e-12, info


@_scenario("K_of_V")
@pytest.mark.parametrize("law", gap.GAP_LAWS)
def test_column_friction_reproduces_the_models_likelihood(results, law):
    """The NumPy mirror of the column law gives the model's own log-likelihood."""
    fit = results("K_of_V").fits[law]
    post, frame = fit.tree["posterior"], fit.spec.observed["obs_column"]
    _, p = gap.column_friction(post, law, velocity_um_s=frame["velocity_um_s"],
                               rh_pct=frame["rh_pct"], constants=PAPER,
                               anchor_decades=fit.timing["settings"]["k_anchor_decades"])
    mean = log_janssen_force(frame["height_mm"].to_numpy() * 1e-3, p=p,
                             direction=frame["direction"].to_numpy())
    sigma = np.asarray(post["sigma_column"]).reshape(-1, 1)
    y = np.log(frame["force_N"].to_numpy())
    mine = -0.5 * ((y - mean) / sigma) ** 2 - np.log(sigma) - 0.5 * math.log(2 * math.pi)
    theirs = np.asarray(fit.tree["log_likelihood"]["obs_column"]).reshape(mine.shape)
    np.testing.assert_allclose(mine, theirs, rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------------
# the decision rule, without sampling
# ---------------------------------------------------------------------------


def _diffs(shared, km):
    return {"shared_vs_best": {"elpd_diff": shared[0], "se": shared[1], "best": "mu_differs"},
            "K_moves_vs_mu_differs": {"elpd_diff": km[0], "se": km[1]}}


@pytest.mark.parametrize("delta_b, shared, km, status, favoured", [
    ((0.010, 0.020), (-25.0, 6.0), (-1.0, 2.0), "gap", None),
    ((0.010, 0.020), (-25.0, 6.0), (-12.0, 3.0), "gap", "mu_differs"),
    ((0.010, 0.020), (-25.0, 6.0), (9.0, 2.0), "gap", "K_moves"),
    ((0.010, 0.020), (-25.0, 6.0), (-3.5, 0.5), "gap", None),   # > 2 se but below 4
    ((-0.002, 0.004), (-1.0, 2.0), (0.5, 1.0), "no gap", None),
    ((-0.002, 0.004), (1.0, 2.0), (0.5, 1.0), "no gap", None),  # shared best
    ((0.010, 0.020), (-3.0, 2.0), (0.5, 1.0), "inconclusive", None),
    ((-0.002, 0.004), (-30.0, 5.0), (0.5, 1.0), "inconclusive", None),
])
def test_decide(delta_b, shared, km, status, favoured):
    f = gap.decide({"ci_low": delta_b[0], "ci_high": delta_b[1]}, _diffs(shared, km))
    assert (f["status"], f["favoured"]) == (status, favoured), f
    assert f["separable"] == (favoured is not None)


def test_scaled_prior_scales_the_spread_and_keeps_the_location():
    from janssen.models.priors import DEFAULT_PRIORS, Prior

    k = gap.scaled_prior(DEFAULT_PRIORS["K"], 3.0)
    assert k.dist == "TruncatedNormal" and k.args["mu"] == 1.08 and k.args["lower"] == 0.0
    assert math.isclose(k.args["sigma"], 0.15)
    u = gap.scaled_prior(Prior("Uniform", {"lower": -1.0, "upper": 1.0}), 3.0)
    assert (u.args["lower"], u.args["upper"]) == (-3.0, 3.0)
    # A positive parameter's prior keeps positive support when widened.
    u = gap.scaled_prior(Prior("Uniform", {"lower": 0.5, "upper": 1.5}), 3.0)
    assert (u.args["lower"], u.args["upper"]) == (0.0, 2.5)
    assert gap.scaled_prior(Prior("Gamma", {"alpha": 2.0, "beta": 1.0}), 3.0) is None


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------

JANSSEN = [sys.executable, "-m", "janssen.inference.cli"]


def test_command_line_json_and_outputs_end_to_end(files, tmp_path):
    """``janssen gap --json --out`` in a subprocess. ``--set K=1.08`` keeps it cheap: the
    K-prior sensitivity is then skipped (and says so), the κ settings change K_moves only."""
    out = tmp_path / "gap-out"
    _, slider, tripod, _ = map(str, files["b_col"])
    # A column the toolkit does not know: ignored, said on stderr, listed in gap.json.
    column = tmp_path / "column_with_ids.csv"
    pd.read_csv(files["b_col"][0]).assign(sample_id=7).to_csv(column, index=False)
    column = str(column)
    proc = subprocess.run([*JANSSEN, "gap", column, slider, tripod, "--json", "--set", "K=1.08",
                           "--draws", "150", "--tune", "150", "--seed", "3", "--out", str(out)],
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    notes = [line for line in proc.stderr.splitlines() if line.startswith("janssen: note:")]
    assert notes == [f"janssen: note: {column}: ignored columns sample_id"], proc.stderr
    assert report["ignored_columns"] == {column: ["sample_id"]}, report.get("ignored_columns")
    assert {"delta_b", "kappa", "models", "sensitivity", "verdict"} <= set(report)
    for name in ("delta_b", "kappa"):
        assert set(report[name]) >= {"mean", "sd", "ci_low", "ci_high"}, report[name]
    assert set(report["models"]) == set(gap.GAP_LAWS)
    for m in report["models"].values():
        assert all(isinstance(m[k], float) for k in ("elpd_loo", "se", "weight")), m
    assert isinstance(report["verdict"], str) and "gap" in report["verdict"]
    assert report["fixed"] == {"K": 1.08}
    sens = report["sensitivity"]
    assert set(sens["settings"]) == {"kappa_sd_x3", "kappa_sd_x1/3", "anchor_slowest",
                                     "anchor_fastest"}, sens
    assert all(v["refit"] + v["reweighted"] == ["K_moves"] for v in sens["settings"].values()), \
        sens
    assert len(sens["skipped"]) == 2 and all("K_sd" in s for s in sens["skipped"]), sens
    written = {p.name for p in out.iterdir()}
    assert written >= {"posterior_shared.nc", "posterior_K_moves.nc", "posterior_mu_differs.nc",
                       "comparison.csv", "sensitivity.csv", "gap.json", "mu_velocity.png",
                       "delta_b.png", "k_velocity.png"}, written
    wall = report["findings"]["one_wall_law"]
    assert {"K_moves_by", "static_K_consistent"} <= set(wall), wall
    assert {"tested", "refuted", "tie_velocity_um_s", "rh_mismatch_pct"} <= set(wall), wall
    assert set(report["findings"]) >= {"status", "separable", "favoured", "one_wall_law",
                                       "k_or_mu", "refuted", "undecided", "gap_assumes"}
    assert report["findings"]["gap_assumes"]["K_prior"] == "K fixed at 1.08"
    assert [t["decades_below_slowest"] for t in sens["static_tie"]] == [1.0, 2.0], sens
    assert "kappa" in sens["prior_dependence"], sens
    assert json.loads((out / "gap.json").read_text()) == report
    table = pd.read_csv(out / "comparison.csv", index_col="model")
    assert set(table.index) == set(gap.GAP_LAWS) and "elpd_loo" in table


def test_command_line_refuses_a_v_ref_where_a_friction_level_meets_its_bound(files):
    """V_ref = 10⁻⁵ µm/s: the slider's law 0.09216 + 0.027·log10 V reaches 0 near
    3.9·10⁻⁴ µm/s, so its level at V_ref would be negative and the positivity bound cuts
    the posterior (the verdict would move with V_ref): one line, exit 2."""
    column, slider, tripod, static = map(str, files["b_col"])
    proc = subprocess.run([*JANSSEN, "gap", column, slider, tripod, static, "--set",
                           "v_ref_um_s=1e-5", "--draws", "100", "--tune", "100", "--seed", "3"],
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("janssen: error")]
    assert len(lines) == 1 and "--set v_ref_um_s=1e-05" in lines[0], proc.stderr[-2000:]
    assert "reaches 0 near" in lines[0] and "Traceback" not in proc.stderr, lines


@pytest.fixture(scope="module")
def shared_law(files):
    """The ``shared`` law compiled for the ``no_gap`` files (its observations ``pm.Data``)."""
    from janssen.inference.gap.compiled import compile_law

    return compile_law(load_datasets(files["no_gap"]), "shared", priors={}, fixed={},
                       constants=PAPER)


def _sample(cl, seed=4):
    from janssen.inference.gap.compiled import sample_law

    return sample_law(cl, draws=60, tune=60, chains=1, seed=seed)


def test_other_data_of_the_same_design_fit_as_a_fresh_compile(shared_law, files):
    """``use_datasets`` puts the b_col files (same design, other observations) into the
    no_gap law's data (``pm.Model.set_data``): the fit is bit for bit the fit of a model compiled
    for the b_col files, and nothing is compiled for it."""
    from janssen.inference.gap.compiled import compile_law, use_datasets

    datasets = load_datasets(files["b_col"])
    fresh = _sample(compile_law(datasets, "shared", priors={}, fixed={}, constants=PAPER))
    fn = shared_law.fn
    reused = _sample(use_datasets(shared_law, datasets))
    assert shared_law.fn is fn and shared_law.datasets_used == 2
    for name in fresh.tree["posterior"].data_vars:
        a, b = fresh.tree["posterior"][name].values, reused.tree["posterior"][name].values
        assert np.array_equal(a, b), (name, np.max(np.abs(a - b)))
    for name in fresh.tree["log_likelihood"].data_vars:
        assert np.array_equal(fresh.tree["log_likelihood"][name].values,
                              reused.tree["log_likelihood"][name].values), name
    # The model's data hold the b_col forces, not the no_gap ones it was built with.
    held = shared_law.spec.model["obs_column_observed"].get_value()
    for name, same in (("b_col", True), ("no_gap", False)):
        log_f = np.log(pd.read_csv(files[name][0])["force_N"].to_numpy())
        assert np.array_equal(held, log_f) is same, name


def test_batched_logp_is_the_samplers_log_density(shared_law):
    """Moment matching's log density (compiled once per law, on first use) is the one NUTS
    samples, at every draw."""
    from janssen.inference.gap.compiled import batched_logp, unconstrained_draws

    fit = _sample(shared_law)
    u = unconstrained_draws(shared_law, fit.tree["posterior"])
    u = np.ascontiguousarray(u.reshape(-1, u.shape[-1]))
    batched = batched_logp(shared_law)(u)
    direct = np.array([shared_law.fn(x)[0] for x in u])
    np.testing.assert_allclose(batched, direct, rtol=1e-10, atol=0)
    assert batched_logp(shared_law) is batched_logp(shared_law)


def test_other_design_is_refused(shared_law, files, tmp_path):
    """A column at other velocities is another graph: ``use_datasets`` says so."""
    from janssen.inference.gap.compiled import use_datasets

    column = _column_own_law(tmp_path, b=0.027, mu_d_ref=0.09216, seed=1,
                             velocities=np.repeat(np.logspace(0.5, 2, 6), 2))
    with pytest.raises(ValueError, match="not of the design"):
        use_datasets(shared_law, load_datasets([column, *files["no_gap"][1:]]))


def test_k_moves_contains_mu_differs_exactly():
    """Why the five-decade b_col case cannot separate: with a free column level, K_moves's
    K_dyn·(V/V_a)^κ·(µ_a + b_slider·d) at κ = 0, K_dyn = K·b_col/b_slider and
    µ_ref = µ_ref,col·b_slider/b_col *is* mu_differs' K·(µ_ref,col + b_col·d) at every
    velocity, so the column forces (and LOO) cannot tell them apart; only the priors and
    the one-wall-law check (the level tie) can."""
    from janssen.models.scenes import column_product

    d = np.linspace(-2.0, 2.0, 41)  # 10 nm/s … 100 µm/s at V_ref = 1 µm/s
    K, mu, b_col, b_slider = 1.08, 0.11023, 0.012, 0.027
    mu_differs = column_product(K=K, mu_ref=mu, decades=d, b=b_col)
    k_moves = column_product(K=K * b_col / b_slider, mu_ref=mu * b_slider / b_col, decades=d,
                             b=b_slider, kappa=0.0)
    np.testing.assert_allclose(k_moves, mu_differs, rtol=1e-14, atol=0)


def test_command_line_wrong_order_is_one_line_and_exit_2(files):
    column, slider = map(str, files["b_col"][:2])
    proc = subprocess.run([*JANSSEN, "gap", slider, column], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "first file must be a column file" in proc.stderr, proc.stderr


def _one_velocity_column(folder):
    frame = simulate("column", _column_design(np.full(4, 16.0)),
                     params={"K": K_TRUE, "mu_d_ref": 0.11, "b": 0.012, "c_rh": 0.0},
                     noise_rel=0.005, seed=1)
    return _write(folder, "column_one_v.csv", frame)


def _stickslip(folder):
    frame = simulate("stickslip", pd.DataFrame({"velocity_um_s": [0.01, 0.1],
                                                "force_min_N": 6.9, "height_mm": 77.0}),
                     params={"K": K_TRUE, "mu_s0": 0.125, "beta_s": 0.018})
    return _write(folder, "stickslip.csv", frame)


@pytest.mark.parametrize("case, message", [
    ("column only", "needs COLUMN.csv SLIDER.csv"),
    ("no slider", "needs a slider file"),
    ("one velocity", "at one velocity"),
    ("stickslip", "janssen gap takes a column file"),
    ("unknown prior", "not a parameter of the gap models"),
    ("bad draws", "--draws must be at least 1"),
])
def test_wrong_inputs_exit_2_with_one_line(files, tmp_path, capsys, case, message):
    column, slider, tripod, _ = map(str, files["b_col"])
    args = {
        "column only": [column],
        "no slider": [column, tripod],
        "one velocity": [str(_one_velocity_column(tmp_path)), slider],
        "stickslip": [column, slider, str(_stickslip(tmp_path))],
        "unknown prior": [column, slider, "--prior", "b=Normal(0, 0.1)"],
        "bad draws": [column, slider, "--draws", "0"],
    }[case]
    assert main(["gap", *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err


# ---------------------------------------------------------------------------
# the rule is not hard-wired: data that can separate K from µ
# ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("truth, favoured", [
    ("K_of_V", "K_moves"),
    pytest.param("b_col", "mu_differs", marks=pytest.mark.xfail(reason=(
        "not a defect: with a free column level K_moves contains mu_differs exactly "
        "(κ = 0, K_dyn = K·b_col/b_slider, µ_ref = µ_ref,col·b_slider/b_col give "
        "K·(µ_ref,col + b_col·d) at every velocity; test_k_moves_contains_mu_differs_exactly), "
        "so no column data over any range of V separate them: Δelpd(K_moves − mu_differs) "
        "= −0.03 ± 1.4 (seed 11), the honest verdict is 'cannot separate'; only the "
        "one-wall-law check (the level tie) tells them apart"), strict=False)),
])
def test_five_decades_at_low_noise_separate_K_from_mu(tmp_path, truth, favoured):
    """Over 10 nm/s … 100 µm/s the product (K + κd)(µ + b d) curves, K(µ + b_col d)
    does not: with 0.1 % force noise LOO tells them apart, in the right direction."""
    v = np.repeat(np.logspace(-2, 2, 9), 2)
    if truth == "K_of_V":
        column = _column_k_of_v(tmp_path, seed=5, velocities=v, noise=0.001)
    else:
        column = _column_own_law(tmp_path, b=0.012, mu_d_ref=0.11023, seed=5, velocities=v,
                                 noise=0.001)
    r = gap.run_gap(load_datasets([column, *_slider_and_static(tmp_path, seed=300)]), seed=11,
                    sensitivity=(), **BUDGET)
    assert r.findings["status"] == "gap", (r.findings, r.differences)
    assert r.findings["favoured"] == favoured, (r.findings, r.differences)
    assert f"the data favour {favoured}" in r.verdict, r.verdict

