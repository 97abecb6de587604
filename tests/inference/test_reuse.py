"""Compile once, fit many (inference/reuse.py): a reused compiled model is the fresh build.

Two datasets of one design differ only in their observed values; a model
compiled for the first and given the second's observations must sample
exactly what a fresh build of the second samples (same seed: the same
draws, bit for bit), and a model differing in anything else (a parameter, a
prior, a fixed value) must not be reused. The rows' covariates, log10(V/V_ref),
RH − RH_ref and a column's heights and directions, are data (``Builder.covariate``):
other velocities, heights or another V_ref are the same compiled model. A few
seconds: NUTS at 200 draws.
"""

import dataclasses

import numpy as np
import pandas as pd
import pytest
from helpers import datasets
from janssen.inference import reuse
from janssen.inference.engines import run_engine
from janssen.inference.loading import load_dataset
from janssen.models.priors import parse_prior
from janssen.models.scenes import build_model


@pytest.fixture(autouse=True)
def _fresh_cache():
    reuse.clear()
    yield
    reuse.clear()


def _spec(datasets, **options):
    """A model as ``janssen.inference.fitting.fit`` builds it, to compile once and reuse:
    its observations as pm.Data. (The same model with constant observations, as
    ``build_model`` makes by default, differs in the last bit of some gradients: the
    rewrites fold the constants.)"""
    return build_model(datasets, observed_as_data=True, **options)


def _fresh(spec):
    """``spec`` as its first fit in a process fits it: on ``freeze_model`` of its model
    (which orders the variables its own way, so a template's draws are a frozen fresh
    build's, not the unfrozen model's)."""
    from pymc.model.transform.optimization import freeze_model

    return dataclasses.replace(spec, model=freeze_model(spec.model))


def _scaled(path, tmp_path, column, factor, name):
    frame = pd.read_csv(path)
    frame[column] = frame[column] * factor
    out = tmp_path / name
    frame.to_csv(out, index=False)
    return load_dataset(out)


def _draws(spec, fn=None, *, engine="nuts", seed=5):
    tree, _ = run_engine(spec.model, engine=engine, draws=200, tune=150, chains=1, seed=seed,
                         initvals=spec.chain_initvals(1, seed), fn=fn)
    post = tree["posterior"]
    return {n: np.asarray(post[n]).ravel() for n in spec.parameters}, tree


@pytest.mark.parametrize("engine", ["nuts", "laplace"])
def test_reused_model_gives_the_fresh_builds_draws(tmp_path, engine):
    path = datasets.column_heights(tmp_path)
    first = load_dataset(path)
    second = _scaled(path, tmp_path, "force_N", 1.04, "second.csv")
    template, fn = reuse.compiled_spec(_spec([first]))
    _draws(template, fn, engine=engine)  # the template fits its own data first
    reused, reused_fn = reuse.compiled_spec(_spec([second]))
    assert reused.model is template.model and reused_fn is fn, "not reused"
    got, tree = _draws(reused, reused_fn, engine=engine)
    want, fresh_tree = _draws(_fresh(_spec([second])), engine=engine)
    for name in want:
        assert np.array_equal(got[name], want[name]), (
            f"{name}: reused differs from fresh by up to "
            f"{np.max(np.abs(got[name] - want[name])):.3g}")
    # The observed data of the result are the second file's, not the template's.
    assert np.array_equal(np.asarray(tree["observed_data"]["obs_column"]),
                          np.asarray(fresh_tree["observed_data"]["obs_column"]))


def test_reuse_serves_the_new_datas_start_and_frames(tmp_path):
    path = datasets.tripod(tmp_path)
    template, _ = reuse.compiled_spec(_spec([load_dataset(path)]))
    second = _spec([_scaled(path, tmp_path, "tilt_deg", 1.1, "t2.csv")])
    reused, _ = reuse.compiled_spec(second)
    assert reused.model is template.model
    assert reused.initvals == second.initvals and reused.observed is second.observed


def test_only_the_observed_values_may_differ(tmp_path):
    path = datasets.column_heights(tmp_path)
    ds = load_dataset(path)
    cm = reuse.compile_model(_spec([ds]))
    assert reuse.same_structure(cm, _spec([_scaled(path, tmp_path, "force_N", 1.1,
                                                         "f.csv")]))
    # the heights are data too (Builder.covariate): other heights are the same structure
    assert reuse.same_structure(cm, _spec([_scaled(path, tmp_path, "height_mm", 1.01,
                                                         "h.csv")]))
    others = {
        "a parameter more (the velocity varies: b)": _spec([load_dataset(
            datasets.column_velocity(tmp_path))]),
        "a prior": _spec([ds], priors=dict([parse_prior(
            "K=TruncatedNormal(mu=1.0, sigma=0.05, lower=0)")])),
        "a fixed value": _spec([ds], fixed={"K": 1.0}),
        "another scene": _spec([load_dataset(datasets.tripod(tmp_path))]),
    }
    for what, spec in others.items():
        assert not reuse.same_structure(cm, spec), f"reused across {what}"


def test_other_velocities_heights_or_v_ref_are_the_same_compiled_model(tmp_path):
    """The offsets log10(V/V_ref) of the column and slider rows and the column's heights
    are data: a file at other velocities or heights, or the same file at V_ref = 100 µm/s,
    reuses the compiled model, and a fit through it is the fresh build's, bit for bit."""
    from janssen.models.constants import PAPER

    column, slider = datasets.column_velocity(tmp_path), datasets.slider(tmp_path)
    first = [load_dataset(column), load_dataset(slider)]
    template, fn = reuse.compiled_spec(_spec(first, column_law="shared"))
    _draws(template, fn)
    faster = [_scaled(column, tmp_path, "velocity_um_s", 3.0, "fast.csv"), first[1]]
    taller = [_scaled(column, tmp_path, "height_mm", 1.2, "tall.csv"), first[1]]
    other_ref = PAPER.with_values(v_ref_um_s=100.0)
    for what, spec in {"other velocities": lambda **k: build_model(faster, column_law="shared",
                                                                   **k),
                       "other heights": lambda **k: build_model(taller, column_law="shared",
                                                                **k),
                       "V_ref = 100": lambda **k: build_model(first, column_law="shared",
                                                              constants=other_ref,
                                                              **k)}.items():
        reused, reused_fn = reuse.compiled_spec(spec(observed_as_data=True))
        assert reused.model is template.model and reused_fn is fn, f"{what}: not reused"
        got, _ = _draws(reused, reused_fn)
        want, _ = _draws(_fresh(spec(observed_as_data=True)))
        for name in want:
            assert np.array_equal(got[name], want[name]), (
                f"{what}, {name}: reused differs from fresh by up to "
                f"{np.max(np.abs(got[name] - want[name])):.3g}")


def test_cache_keeps_the_most_recent_models_only(tmp_path, monkeypatch):
    monkeypatch.setattr(reuse, "MAX_MODELS", 1)  # each compile costs seconds: keep it short
    ds = load_dataset(datasets.tripod(tmp_path))  # the smallest model

    def spec(centre):  # another prior centre: a model of its own
        return _spec([ds], priors=dict([parse_prior(
            f"mu_s_static=TruncatedNormal(mu={centre}, sigma=0.05, lower=0)")]))

    old, recent = reuse.compiled_spec(spec(0.15))[0], reuse.compiled_spec(spec(0.16))[0]
    assert reuse.compiled_spec(spec(0.16))[0].model is recent.model, "recent model not reused"
    assert reuse.compiled_spec(spec(0.15))[0].model is not old.model, (
        "the oldest model was kept past MAX_MODELS")


def test_stick_slip_models_of_one_design_are_one_compiled_model(tmp_path):
    """Stick-slip files of one design, other F_max and F_min (as in an SBC), and other
    rows sticking (an SBC's simulations stick on different rows): one compiled model,
    whose draws and data-derived deterministic (the inverted K·µs of each row, a
    pm.Data) are the fresh build's, bit for bit. Before, that deterministic, and the
    rows of each branch, were constants of the graph, and every set of sticking rows
    compiled anew."""
    from janssen.data import path as data_path

    source = data_path("stickslip.csv")
    first = load_dataset(source)
    frame = pd.read_csv(source)
    frame["force_max_N"] *= 1.002
    frame["force_min_N"] += 0.01
    frame.to_csv(tmp_path / "second.csv", index=False)
    steady = frame.copy()
    last_stick = steady.index[steady["regime"] == "stick-slip"][-1]
    steady.loc[last_stick, ["force_max_N", "force_min_N", "t_stick_s"]] = np.nan
    steady.loc[last_stick, "regime"] = "steady"
    steady.to_csv(tmp_path / "third.csv", index=False)
    template, fn = reuse.compiled_spec(_spec([first]))
    _draws(template, fn)
    for name, what in (("second.csv", "other observations"),
                       ("third.csv", "another row steady")):
        ds = load_dataset(tmp_path / name)
        reused, reused_fn = reuse.compiled_spec(_spec([ds]))
        assert reused.model is template.model and reused_fn is fn, f"not reused: {what}"
        got, tree = _draws(reused, reused_fn)
        want, fresh_tree = _draws(_fresh(_spec([ds])))
        for p in want:
            assert np.array_equal(got[p], want[p]), (
                f"{what}: {p} reused differs from fresh by up to "
                f"{np.max(np.abs(got[p] - want[p])):.3g}")
        assert np.array_equal(np.asarray(tree["posterior"]["mu_s_inverted"]),
                              np.asarray(fresh_tree["posterior"]["mu_s_inverted"])), \
            f"{what}: the reused model kept the template's inverted K·µs"


def test_a_kept_fit_result_does_not_change_when_a_later_fit_swaps_data(tmp_path):
    """Fit A, keep its result, fit B of the same design through the reused compiled model:
    A's result, its model's observed data, its tree's observed data and posterior
    predictive, and its summary are what they were. Before, the reused model's observed
    values were swapped in place (``model.rvs_to_values``), so a kept result's
    ``spec.model`` read B's data."""
    from janssen.inference.fitting import fit

    path = datasets.column_heights(tmp_path)
    first, second = load_dataset(path), _scaled(path, tmp_path, "force_N", 1.3, "b.csv")
    a = fit([first], draws=100, tune=100, chains=1, seed=3)

    def snapshot(result):
        model = result.spec.model
        obs = {rv.name: np.array(model.rvs_to_values[rv].eval()) for rv in model.observed_RVs}
        return (obs, np.array(result.tree["observed_data"]["obs_column"]),
                np.array(result.tree["posterior_predictive"]["obs_column"]),
                {k: dict(v) for k, v in result.summary.items()})

    before = snapshot(a)
    b = fit([second], draws=100, tune=100, chains=1, seed=3)
    after = snapshot(a)
    assert np.array_equal(before[0]["obs_column"], after[0]["obs_column"]), (
        "A's model now holds other observations: max change "
        f"{np.max(np.abs(before[0]['obs_column'] - after[0]['obs_column'])):.3g}")
    for k, what in ((1, "observed data"), (2, "posterior predictive")):
        assert np.array_equal(before[k], after[k]), f"A's {what} changed after fitting B"
    assert before[3] == after[3], "A's summary changed after fitting B"
    # and B was fitted to B's data, through the compiled model of A's design
    assert np.allclose(np.exp(np.asarray(b.tree["observed_data"]["obs_column"])),
                       second.frame["force_N"].to_numpy(), rtol=1e-12), "B's data not fitted"
    assert not np.array_equal(before[1], np.asarray(b.tree["observed_data"]["obs_column"]))


def test_the_posterior_predictive_in_one_call_is_pymcs(tmp_path):
    """The posterior predictive drawn in one call of a function compiled once a model
    (reuse.add_posterior_predictive) is ``pm.sample_posterior_predictive``'s for the same
    posterior and seed, bit for bit, layout included; and a second dataset through the
    reused model draws the second's."""
    import pymc as pm

    path = datasets.column_heights(tmp_path)
    template, fn = reuse.compiled_spec(_spec([load_dataset(path)]))
    for spec in (template, reuse.compiled_spec(_spec([_scaled(path, tmp_path, "force_N", 1.2,
                                                              "p.csv")]))[0]):
        _, tree = _draws(spec, fn)
        ours = reuse.add_posterior_predictive(tree, spec.model, 7)["posterior_predictive"]
        theirs = pm.sample_posterior_predictive(tree, model=spec.model, random_seed=7,
                                                progressbar=False)["posterior_predictive"]
        for name in theirs.data_vars:
            a, b = ours[name], theirs[name]
            assert a.dims == b.dims and a.shape == b.shape, f"{name}: {a.dims} vs {b.dims}"
            assert np.array_equal(a.values, b.values), (
                f"{name}: differs from PyMC's by up to {np.max(np.abs(a.values - b.values))}")


def _sampled(name, seed=5):
    """A short chain of the bundled file ``name`` through its compiled model."""
    from janssen.data import path
    from janssen.inference.loading import load_datasets

    spec, fn = reuse.compiled_spec(_spec(load_datasets([path(name)])))
    tree, _ = run_engine(spec.model, engine="nuts", draws=100, tune=100, chains=2, seed=seed,
                         initvals=spec.chain_initvals(2, seed), fn=fn)
    return spec, tree


@pytest.mark.parametrize("name", ["column_height_16um.csv", "stickslip.csv"])
def test_predictive_and_log_likelihood_in_one_call_are_pymcs(name):
    """The posterior predictive and the pointwise log likelihood, each from one call of a
    function compiled once a model, are PyMC's (``pm.sample_posterior_predictive``,
    ``pm.compute_log_likelihood``) bit for bit, layout included, on the column file and
    on the column stick-slip file, whose observations have the size of their data
    (dropped where redundant; PyMC's loop over the draws took 3–5 s of a refit there)."""
    import pymc as pm

    spec, tree = _sampled(name)
    assert reuse.predictive_in_one_call(spec.model), "the predictive is not drawn in one call"
    ours = reuse.add_posterior_predictive(tree.copy(), spec.model, 7)["posterior_predictive"]
    theirs = pm.sample_posterior_predictive(tree, model=spec.model, random_seed=7,
                                            progressbar=False)["posterior_predictive"]
    ours_ll = reuse.add_log_likelihood(tree.copy(), spec.model)["log_likelihood"]
    theirs_ll = pm.compute_log_likelihood(tree.copy(), model=spec.model, progressbar=False,
                                          extend_inferencedata=False)
    for group, a_set, b_set in (("predictive", ours, theirs), ("log likelihood", ours_ll,
                                                                theirs_ll)):
        assert set(a_set.data_vars) == set(b_set.data_vars), group
        for v in b_set.data_vars:
            a, b = a_set[v], b_set[v]
            assert a.dims == b.dims and a.shape == b.shape, f"{group} {v}: {a.dims} vs {b.dims}"
            assert np.array_equal(a.values, b.values), (
                f"{group} {v}: differs from PyMC's by up to {np.max(np.abs(a.values - b.values))}")
