"""Bulk ESS, R-hat and the posterior summary against ArviZ on the same draws.

:mod:`janssen.inference.convergence` re-implements ArviZ 1's estimators so that
a fit need not import ``arviz_stats`` (and its LOO machinery); these tests hold
it to ``arviz_stats`` (the independent reference) to 1e-10, on chains with
known autocorrelation, ties, one chain, odd lengths and the smallest sizes.
"""

import numpy as np
import pytest
from arviz_base import from_dict
from janssen.inference.convergence import MIN_DRAWS, ess_bulk, ess_tail, r_hat, split_chains
from janssen.inference.summary import summarize

arviz_stats = pytest.importorskip("arviz_stats")


def _ar1(rng, chains, draws, rho, offsets=None):
    """AR(1) chains ``x_t = ρ x_{t−1} + √(1−ρ²) e_t`` (stationary, unit variance)."""
    x = np.empty((chains, draws))
    x[:, 0] = rng.standard_normal(chains)
    for t in range(1, draws):
        x[:, t] = rho * x[:, t - 1] + np.sqrt(1 - rho**2) * rng.standard_normal(chains)
    return x + (0.0 if offsets is None else np.asarray(offsets)[:, None])


def _arviz(draws):
    table = arviz_stats.summary(from_dict({"posterior": {"a": draws}}), kind="all",
                                ci_prob=0.94, ci_kind="eti", round_to="none")
    return table.loc["a"]


CASES = {
    "iid, 2 chains": lambda rng: rng.standard_normal((2, 1000)),
    "AR(1) 0.9, 4 chains": lambda rng: _ar1(rng, 4, 500, 0.9),
    "chains apart": lambda rng: _ar1(rng, 2, 400, 0.5, offsets=[0.0, 1.5]),
    "odd length, 3 chains": lambda rng: _ar1(rng, 3, 1001, 0.3),
    "one chain": lambda rng: _ar1(rng, 1, 300, 0.6),
    "ties (rounded draws)": lambda rng: np.round(rng.standard_normal((2, 500)), 1),
    "smallest: 2 x 4 draws": lambda rng: rng.standard_normal((2, MIN_DRAWS)),
    "anticorrelated": lambda rng: _ar1(rng, 2, 600, -0.6),
}


@pytest.mark.parametrize("case", list(CASES))
def test_ess_bulk_and_r_hat_equal_arviz_stats(case):
    draws = CASES[case](np.random.default_rng(len(case)))
    ref = _arviz(draws)
    assert ess_bulk(draws) == pytest.approx(ref["ess_bulk"], rel=1e-10, nan_ok=True), case
    assert r_hat(draws) == pytest.approx(ref["r_hat"], rel=1e-10, nan_ok=True), case
    # ArviZ's thinning rule's tail ESS (5 % and 95 % quantiles; its summary's uses 11/89 %)
    tail = arviz_stats.base.array_stats.ess(draws, method="tail", prob=0.95)
    assert ess_tail(draws) == pytest.approx(tail, rel=1e-10, nan_ok=True), case


def test_ess_of_an_ar1_chain_is_near_its_known_value():
    # Truth: ESS = S (1 − ρ)/(1 + ρ) for AR(1); at ρ = 0.8, S = 4·5000: 2222.
    rng = np.random.default_rng(7)
    draws = _ar1(rng, 4, 5000, 0.8)
    truth = draws.size * 0.2 / 1.8
    assert abs(ess_bulk(draws) / truth - 1) < 0.1, f"ESS {ess_bulk(draws):.0f}, truth {truth:.0f}"


def test_r_hat_flags_chains_at_different_levels():
    rng = np.random.default_rng(3)
    mixed = _ar1(rng, 2, 1000, 0.2)
    apart = _ar1(rng, 2, 1000, 0.2, offsets=[0.0, 1.0])
    assert r_hat(mixed) < 1.01 < 1.1 < r_hat(apart), (r_hat(mixed), r_hat(apart))


def test_too_few_draws_or_chains_give_nan_not_a_number():
    rng = np.random.default_rng(0)
    assert np.isnan(r_hat(rng.standard_normal((1, 100))))  # one chain: no R-hat
    assert np.isnan(r_hat(rng.standard_normal((2, MIN_DRAWS - 1))))
    assert np.isnan(ess_bulk(rng.standard_normal((2, MIN_DRAWS - 1))))
    with_nan = rng.standard_normal((2, 100))
    with_nan[0, 5] = np.nan
    assert np.isnan(ess_bulk(with_nan)) and np.isnan(r_hat(with_nan))


def test_constant_draws_count_every_draw_and_have_no_r_hat():
    draws = np.full((2, 100), 0.3)
    assert ess_bulk(draws) == 200 == _arviz(draws)["ess_bulk"]
    assert np.isnan(r_hat(draws))


def test_split_chains_keeps_the_first_and_last_halves():
    a = np.arange(14.0).reshape(2, 7)
    assert np.array_equal(split_chains(a), [[0, 1, 2], [7, 8, 9], [4, 5, 6], [11, 12, 13]])


def test_summary_equals_arviz_stats_summary():
    rng = np.random.default_rng(11)
    posterior = {"K": 1.08 + 0.05 * _ar1(rng, 2, 800, 0.7),
                 "sigma": np.exp(-3 + 0.2 * _ar1(rng, 2, 800, 0.2))}
    tree = from_dict({"posterior": posterior})
    ours = summarize(tree, ["K", "sigma"], ci_prob=0.9)
    ref = arviz_stats.summary(tree, ci_prob=0.9, ci_kind="eti", kind="all", round_to="none")
    for name in ("K", "sigma"):
        row = ref.loc[name]
        expected = {"mean": row["mean"], "sd": row["sd"], "ci_low": row["eti90_lb"],
                    "ci_high": row["eti90_ub"], "ess_bulk": row["ess_bulk"],
                    "r_hat": row["r_hat"]}
        for key, value in expected.items():
            assert ours[name][key] == pytest.approx(value, rel=1e-10), (name, key)


@pytest.mark.parametrize("values", [
    np.random.default_rng(0).normal(size=1000),
    np.random.default_rng(1).integers(0, 5, size=(4, 100)).astype(float),  # many ties
    np.array([1.0]),
    np.array([2.0, 2.0, 2.0]),
    np.array([np.inf, -np.inf, 0.0, 0.0, -1e-300]),
], ids=["continuous", "ties", "one", "all-equal", "infinite"])
def test_average_ranks_equal_scipy_rankdata(values):
    """The NumPy ranks (no scipy.stats import in a fit) are scipy's 'average' ranks."""
    from janssen.inference.convergence import average_ranks
    from scipy.stats import rankdata

    expected = rankdata(values, method="average").ravel()
    got = average_ranks(values)
    assert np.array_equal(got, expected), f"first differing rank at {np.argmax(got != expected)}"


def _row(ess, r_hat):
    return {"mean": 0.0, "sd": 1.0, "ci_low": -2.0, "ci_high": 2.0, "ess_bulk": ess,
            "r_hat": r_hat}


def test_failed_diagnostics_say_which_parameter_and_how_many_draws():
    """A short ESS names its parameter and the --draws that would reach 400 with a
    fifth to spare (ESS grows about linearly with draws); divergences are told
    apart (more draws do not remove their bias); passing diagnostics say nothing."""
    from janssen.inference.summary import diagnostics_advice

    summary = {"rho": _row(191.0, 1.007), "mu": _row(620.0, 1.002), "pred": _row(None, None)}
    failed = {"divergences": 0, "max_r_hat": 1.007, "min_ess_bulk": 191.0, "ok": False}
    (line,) = diagnostics_advice(summary, failed, draws=1000)
    assert "bulk ESS of rho is 191" in line and "--draws 2600" in line, line
    assert "R-hat" not in line, line
    summary["mu"]["r_hat"] = 1.028
    (line,) = diagnostics_advice(summary, {**failed, "max_r_hat": 1.028}, draws=1000)
    assert "R-hat of mu is 1.028" in line and "rho" in line, line
    lines = diagnostics_advice({"mu": _row(900.0, 1.001)},
                               {**failed, "divergences": 3, "min_ess_bulk": 900.0}, draws=500)
    assert len(lines) == 1 and "3 divergent" in lines[0] and "--draws" not in lines[0], lines
    assert diagnostics_advice(summary, {**failed, "ok": True}, draws=1000) == []


def test_e_bfmi_equals_arviz_stats_bfmi():
    from arviz_stats import bfmi
    from janssen.inference.convergence import e_bfmi

    rng = np.random.default_rng(5)
    # an AR(1) energy of φ = 0.9 moves little between transitions (E-BFMI ≈ 2(1 − φ)),
    # an independent one a lot (≈ 2)
    white = rng.standard_normal((3, 500))
    slow = np.zeros((3, 500))
    for t in range(1, 500):
        slow[:, t] = 0.9 * slow[:, t - 1] + white[:, t]
    for energy in (white, slow):
        tree = from_dict({"sample_stats": {"energy": energy}})
        want = np.asarray(bfmi(tree)["energy"])
        assert np.allclose(e_bfmi(energy), want, rtol=1e-12), (e_bfmi(energy), want)
    assert np.all(e_bfmi(slow) < 0.3) and np.all(e_bfmi(white) > 1.5)


def _tree_with_stats(**stats):
    import xarray as xr

    posterior = xr.Dataset({"x": (("chain", "draw"), np.zeros((2, 100)))})
    data = xr.Dataset({k: (("chain", "draw"), np.asarray(v)) for k, v in stats.items()})
    return xr.DataTree.from_dict({"posterior": posterior, "sample_stats": data})


def test_tree_depth_saturation_and_low_e_bfmi_fail_the_diagnostics():
    """arviz_stats.diagnose's checks beside R-hat and ESS: any transition at the tree-depth
    cap, and a chain whose E-BFMI is under 0.3, fail ``ok`` and are reported in
    ``tree_depth_saturated`` (a count) and ``min_e_bfmi``; each says what to do."""
    from janssen.inference.summary import diagnostics, diagnostics_advice, format_footer

    rng = np.random.default_rng(2)
    good = {"x": _row(900.0, 1.001)}
    white = rng.standard_normal((2, 100))
    slow = np.cumsum(rng.standard_normal((2, 100)), axis=1)  # a random walk: E-BFMI ≈ 0
    capped = np.zeros((2, 100), bool)
    capped[1, 7] = True
    plain = dict(diverging=np.zeros((2, 100), bool), energy=white,
                 reached_max_treedepth=np.zeros((2, 100), bool))
    d = diagnostics(_tree_with_stats(**plain), good)
    assert d["ok"] and d["tree_depth_saturated"] == 0 and d["min_e_bfmi"] > 1.0, d
    d = diagnostics(_tree_with_stats(**{**plain, "reached_max_treedepth": capped}), good)
    assert not d["ok"] and d["tree_depth_saturated"] == 1, d
    (line,) = diagnostics_advice(good, d, draws=100)
    assert "1 transitions reached the tree-depth cap" in line, line
    d = diagnostics(_tree_with_stats(**{**plain, "energy": slow}), good)
    assert not d["ok"] and d["min_e_bfmi"] < 0.3, d
    (line,) = diagnostics_advice(good, d, draws=100)
    assert "E-BFMI" in line and "under 0.3" in line, line
    assert "min E-BFMI" in format_footer(d)
    # an approximation has no sample_stats: neither check applies
    import xarray as xr

    tree = xr.DataTree.from_dict({"posterior": xr.Dataset({"x": (("chain", "draw"),
                                                                 np.zeros((2, 100)))})})
    d = diagnostics(tree, good)
    assert d["ok"] and d["tree_depth_saturated"] == 0 and d["min_e_bfmi"] is None, d
