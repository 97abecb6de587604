"""Every engine on the smallest scene: truth recovered, agreement with the grid.

The scene is the bundled tripod file (data/README.md: twenty angles simulated
at µs = tan θ = 0.170 with 3 % noise, i.e. sd 0.289°): two free dimensions, so
the grid quadrature is an exact reference. Each engine run costs 1–5 s on two
cores (compilation included); the grid reference ~2 s. nutpie (its Numba
compile alone takes ~10 s) and the full benchmark are marked ``slow``; the
benchmark's ``--quick`` run (~2 min) is in the default suite.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from janssen.data import path
from janssen.inference.engines import (
    ENGINES,
    EngineUnavailable,
    _reported_function,
    _reported_outputs,
    grid_quadrature,
    laplace_approximation,
    run_engine,
)
from janssen.inference.errors import UsageError
from janssen.inference.loading import load_datasets
from janssen.inference.unconstrained import ravel_point, raveled_function, value_layout
from janssen.models.scenes import build_model

TRUTH = {"mu_s_static": 0.17, "sigma_tilt": 0.03 * 9.648}
SEED = 3

#: Largest accepted |mean − grid mean| in grid sds, and |sd/grid sd − 1|, per
#: engine with its default budget (MCMC: ~4/sqrt(ESS); the approximations:
#: their bias on this slightly skewed posterior, measured, with a margin).
TOLERANCE = {"nuts": (0.15, 0.12), "laplace": (0.45, 0.2), "advi": (0.6, 0.6),
             "grid": (0.1, 0.1), "nutpie": (0.15, 0.12)}


@pytest.fixture(scope="module")
def tripod():
    return build_model(load_datasets([path("tripod.csv")]))


@pytest.fixture(scope="module")
def reference(tripod):
    grid = grid_quadrature(tripod.model, points_per_dim=201, initvals=tripod.initvals)
    assert grid.edge_mass < 1e-8, f"grid truncates the posterior (edge {grid.edge_mass:.1e})"
    return grid.moments()


def _fit(spec, engine, **kw):
    tree, timing = run_engine(spec.model, engine=engine, draws=1000, chains=2, seed=SEED,
                              initvals=spec.chain_initvals(2, SEED), **kw)
    post = tree["posterior"]
    moments = {n: (float(post[n].mean()), float(post[n].std())) for n in TRUTH}
    return tree, moments


def _engine_runs(engine):
    if engine == "nutpie":
        pytest.importorskip("nutpie")
    return engine


@pytest.mark.parametrize("engine", [e for e in ENGINES if e != "nutpie"])
def test_engine_recovers_the_truth_and_agrees_with_the_grid(tripod, reference, engine):
    tree, moments = _fit(tripod, engine)
    post = tree["posterior"]
    assert post["mu_s_static"].dims == ("chain", "draw")
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 1000
    assert "observed_data" in tree.children, "every engine records the observed data"
    problems = []
    for name, truth in TRUTH.items():
        mean, sd = moments[name]
        miss = (mean - truth) / sd
        if abs(miss) > 3:
            problems.append(f"{engine}: {name} truth {truth:.4g}, mean {mean:.4g} ± {sd:.2g}: "
                            f"misses by {miss:+.1f} sd")
        ref_mean, ref_sd = reference[name]
        mean_tol, sd_tol = TOLERANCE[engine]
        err = abs(mean - ref_mean) / ref_sd
        if err > mean_tol:
            problems.append(f"{engine}: {name} mean {mean:.5g} vs grid {ref_mean:.5g}: "
                            f"{err:.2f} grid sd > {mean_tol}")
        rel = abs(sd / ref_sd - 1)
        if rel > sd_tol:
            problems.append(f"{engine}: {name} sd {sd:.3g} vs grid {ref_sd:.3g}: "
                            f"{100 * rel:.0f} % > {100 * sd_tol:.0f} %")
    assert not problems, "; ".join(problems)


@pytest.mark.slow
def test_nutpie_recovers_the_truth(tripod, reference):
    pytest.importorskip("nutpie")
    _, moments = _fit(tripod, "nutpie")
    for name, truth in TRUTH.items():
        mean, sd = moments[name]
        assert abs(mean - truth) < 3 * sd, f"nutpie: {name} truth {truth}, mean {mean} ± {sd}"


@pytest.mark.slow
def test_nutpie_takes_the_warm_start_the_target_and_reuses_its_compiled_model():
    """One compile per model (~10–17 s of Numba): a refit after ``pm.set_data`` takes
    the compiled model with the new data (``with_data``) and its posterior follows
    them; the chains start about the Laplace mode, and ``target_accept`` reaches
    nutpie (its mean acceptance rises with it)."""
    pytest.importorskip("nutpie")
    import pymc as pm

    rng = np.random.default_rng(0)
    with pm.Model() as model:
        y = pm.Data("y", rng.normal(1.0, 1.0, 50))
        mu = pm.Normal("mu", 0.0, 10.0)
        pm.Normal("obs", mu, 1.0, observed=y, shape=y.shape)
    first, info = run_engine(model, engine="nutpie", draws=500, chains=2, seed=1,
                             target_accept=0.6)
    assert info["warm_start"], info
    with model:
        pm.set_data({"y": rng.normal(-3.0, 1.0, 50)})
    second, info2 = run_engine(model, engine="nutpie", draws=500, chains=2, seed=1,
                               target_accept=0.95)
    assert info2["compile_s"] < 0.2 * info["compile_s"], (info["compile_s"], info2["compile_s"])
    m1, m2 = float(first["posterior"]["mu"].mean()), float(second["posterior"]["mu"].mean())
    assert abs(m1 - 1.0) < 0.5 and abs(m2 + 3.0) < 0.5, (m1, m2)
    acc = [float(t["sample_stats"]["mean_tree_accept"].mean()) for t in (first, second)]
    assert acc[0] < 0.8 < acc[1], f"mean acceptance {acc} for targets 0.6 and 0.95"
    assert "reached_max_treedepth" in second["sample_stats"]


def test_nutpie_missing_is_a_one_line_usage_message(tripod, monkeypatch):
    monkeypatch.setitem(sys.modules, "nutpie", None)  # import nutpie -> ImportError
    with pytest.raises(EngineUnavailable, match=r"pip install 'janssen\[nutpie\]'"):
        run_engine(tripod.model, engine="nutpie", draws=10, chains=1)


def test_grid_refuses_more_than_three_dimensions():
    spec = build_model(load_datasets([path("stickslip.csv")]))
    with pytest.raises(UsageError, match="at most 3 free"):
        run_engine(spec.model, engine="grid", draws=10, chains=1)


def test_laplace_mode_is_a_stationary_point_with_a_positive_definite_covariance(tripod):
    lap = laplace_approximation(tripod.model, initvals=tripod.initvals)
    assert lap.converged, "BFGS did not converge on a two-parameter posterior"
    assert np.all(np.linalg.eigvalsh(lap.cov) > 0)
    # the covariance is the inverse Hessian: compare with a finite-difference logp curvature
    from janssen.inference.unconstrained import logp_dlogp

    fn = logp_dlogp(tripod.model)
    h = 1e-4 * lap.sd
    for i in range(len(lap.mode)):
        e = np.zeros_like(lap.mode)
        e[i] = h[i]
        curv = (fn(lap.mode + e)[0] - 2 * fn(lap.mode)[0] + fn(lap.mode - e)[0]) / h[i] ** 2
        precision = np.linalg.inv(lap.cov)[i, i]
        assert abs(-curv / precision - 1) < 1e-3, f"dim {i}: curvature {-curv} vs {precision}"


def test_fit_adds_log_likelihood_and_predictive_for_an_approximation():
    from janssen.inference.fitting import fit

    result = fit(load_datasets([path("tripod.csv")]), engine="laplace", draws=200, seed=SEED)
    for group in ("posterior", "log_likelihood", "posterior_predictive", "observed_data"):
        assert group in result.tree.children, f"laplace fit lacks {group}"
    assert result.diagnostics["divergences"] == 0


def test_nuts_chain_draws_do_not_depend_on_how_many_chains_run(tripod):
    # each chain has its own generator and its own Laplace start: chain 0 of a
    # one-chain run is chain 0 of a three-chain run, draw for draw
    one, _ = run_engine(tripod.model, engine="nuts", draws=200, chains=1, seed=SEED,
                        initvals=tripod.chain_initvals(1, SEED))
    three, _ = run_engine(tripod.model, engine="nuts", draws=200, chains=3, seed=SEED,
                          initvals=tripod.chain_initvals(3, SEED))
    a = one["posterior"]["mu_s_static"].values
    b = three["posterior"]["mu_s_static"].values
    assert a.shape == (1, 200) and b.shape == (3, 200)
    assert np.array_equal(a[0], b[0]), "chain 0 changed with the number of chains"
    assert not np.array_equal(b[0], b[1]), "two chains drew the same sequence"


def test_nuts_records_the_samplers_statistics(tripod):
    tree, _ = _fit(tripod, "nuts")
    stats = tree["sample_stats"]
    for name in ("diverging", "tree_depth", "n_steps", "acceptance_rate", "energy", "lp",
                 "step_size", "reached_max_treedepth"):
        assert name in stats and stats[name].dims == ("chain", "draw"), f"sample_stats lacks {name}"
    # lp is the model's log density at each draw (the unconstrained one NUTS samples)
    from janssen.inference.unconstrained import (
        forward_transforms,
        logp_dlogp,
        ravel_point,
        to_unconstrained,
        value_layout,
    )

    fn = logp_dlogp(tripod.model)
    layout = value_layout(tripod.model)
    forward = forward_transforms(tripod.model)
    post = tree["posterior"]
    for c, d in ((0, 0), (1, 999)):
        point = to_unconstrained(forward, {rv: post[rv].values[c, d] for rv in forward})
        lp = float(fn(ravel_point(point, layout))[0])
        recorded = float(stats["lp"].values[c, d])
        assert abs(lp - recorded) < 1e-8 * max(1.0, abs(lp)), \
            f"draw ({c}, {d}): recorded lp {recorded} vs the model's {lp}"


def test_benchmark_quick_runs_end_to_end(tmp_path):
    out = tmp_path / "bench"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "benchmark",
                           "--quick", "--out", str(out)], capture_output=True, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("benchmark.csv", "benchmark_parameters.csv", "error_vs_time.png",
                 "stability.csv", "speed.json"):
        assert (out / name).exists(), f"benchmark --quick did not write {name}"
    import pandas as pd

    table = pd.read_csv(out / "benchmark.csv")
    assert set(table["scene"]) == {"column", "slider", "stickslip", "tripod", "static"}
    assert {"nuts", "laplace", "advi", "grid", "curve_fit"} <= set(table["engine"])
    assert np.isfinite(table["max_mean_err_sd"]).all()
    assert "mean_err" in proc.stdout and "stability" not in proc.stderr.lower()
    json.loads((out / "speed.json").read_text())


def test_the_compiled_gradient_is_a_fresh_array_at_every_call(tripod):
    # the NUTS loop keeps the gradient of each trajectory end while it evaluates others
    # (inference/sampler.py): an output buffer reused between calls would corrupt them
    from janssen.inference.engines import _trusted
    from janssen.inference.unconstrained import logp_dlogp

    # with its input checks on and off (the NUTS loop calls it trusted)
    for name, fn in (("checked", logp_dlogp(tripod.model)),
                     ("trusted", _trusted(logp_dlogp(tripod.model)))):
        x = np.zeros(len(fn(np.zeros(2))[1]))
        lp1, g1 = fn(x)
        kept_lp, kept_g = float(lp1), np.array(g1)
        lp2, g2 = fn(x + 0.1)
        assert g2 is not g1 and np.array_equal(g1, kept_g) and float(lp1) == kept_lp, \
            f"{name}: a second call changed the first call's outputs"
        assert not np.array_equal(g1, g2), "the two points should have different gradients"


def test_trees_are_laid_out_as_arviz_lays_them_out():
    """The engines build their DataTree groups themselves (``arviz_base`` costs ~0.27 s
    to import); the layout must be ``arviz_base.from_dict``'s: dimension names, their
    order, coordinates and values, for scalars, vectors and the sample-less
    observed_data."""
    import xarray as xr
    from arviz_base import from_dict
    from janssen.inference.engines import _dataset

    rng = np.random.default_rng(3)
    posterior = {"K": rng.normal(size=(2, 5)), "mu": rng.normal(size=(2, 5, 3)),
                 "H": rng.normal(size=(2, 5, 2, 4))}
    observed = {"obs": rng.normal(size=7), "level": np.float64(1.5)}
    want = from_dict({"posterior": posterior, "observed_data": observed})
    for group, got in (("posterior", _dataset(posterior, ("chain", "draw"))),
                       ("observed_data", _dataset(observed, ()))):
        expected = want[group].to_dataset()
        for name in expected.data_vars:
            assert got[name].dims == expected[name].dims, (group, name, got[name].dims)
        xr.testing.assert_identical(got.drop_attrs(), expected.drop_attrs())


def _isolated_start_target(x):
    """A unit Gaussian on |x| < 10, and x = 20 a lone point of finite density: every
    trajectory from there lands where the density is zero (a divergence), so a chain
    started at 20 returns 20 at every transition, as the gap study's stuck chain did."""
    if x[0] == 20.0 or abs(x[0]) < 10.0:
        return -0.5 * float(x[0]) ** 2, -np.asarray(x, float)
    return -np.inf, np.zeros(1)


def test_a_chain_stuck_at_its_start_is_restarted_from_the_next():
    from janssen.inference.engines import STUCK_FRACTION, restarting_chain, stuck_fraction
    from janssen.inference.sampler import nuts_chain

    kw = dict(draws=200, tune=100, inverse_mass=np.ones(1))
    # the construction sticks: the plain chain never leaves x = 20
    X, stats, _ = nuts_chain(_isolated_start_target, np.array([20.0]),
                             rng=np.random.default_rng([0, 0, 0x4E75]), **kw)
    assert stuck_fraction(X) > STUCK_FRACTION and np.all(X == 20.0), \
        f"the constructed start did not stick (stuck fraction {stuck_fraction(X):.2f})"
    X, stats, info = restarting_chain(_isolated_start_target,
                                      [np.array([20.0]), np.array([0.0])], seed=0, chain=0, **kw)
    assert info["restarts"] == 1, info
    assert stuck_fraction(X) < 0.2 and np.all(np.abs(X) < 10), \
        f"after the restart: stuck fraction {stuck_fraction(X):.2f}, draws {X.min()}–{X.max()}"
    assert abs(X.mean()) < 0.4 and 0.7 < X.std() < 1.3, (X.mean(), X.std())


def test_a_chain_that_moves_keeps_the_draws_it_always_gave():
    from janssen.inference.engines import restarting_chain
    from janssen.inference.sampler import nuts_chain

    kw = dict(draws=100, tune=50, inverse_mass=np.ones(1))
    X, _, info = restarting_chain(_isolated_start_target, [np.array([1.0]), np.array([0.0])],
                                  seed=4, chain=1, **kw)
    plain, _, _ = nuts_chain(_isolated_start_target, np.array([1.0]),
                             rng=np.random.default_rng([4, 1, 0x4E75]), **kw)
    assert info["restarts"] == 0 and np.array_equal(X, plain)


@pytest.mark.parametrize("name", ["column_height_16um.csv", "tripod.csv"])
def test_the_reported_values_of_all_draws_at_once_are_row_by_rows_to_the_bit(name):
    """The posterior tree's values come from one call over all draws (a vectorised
    graph, engines._rows_function): the same numbers as the function of one draw."""
    model = build_model(load_datasets([path(name)])).model
    x0 = ravel_point(model.initial_point(), value_layout(model))
    X = x0 + 0.1 * np.random.default_rng(0).standard_normal((50, len(x0)))
    names, rows = _reported_function(model)
    single = raveled_function(model, _reported_outputs(model)[1])
    got = rows(X)
    for k, name_k in enumerate(names):
        want = np.stack([np.asarray(single(x)[k]) for x in X])
        assert got[k].shape == want.shape and np.array_equal(got[k], want), name_k
