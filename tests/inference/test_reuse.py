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
    template, fn = reuse.compiled_spec(build_model([first]))
    _draws(template, fn, engine=engine)  # the template fits its own data first
    reused, reused_fn = reuse.compiled_spec(build_model([second]))
    assert reused.model is template.model and reused_fn is fn, "not reused"
    got, tree = _draws(reused, reused_fn, engine=engine)
    want, fresh_tree = _draws(build_model([second]), engine=engine)
    for name in want:
        assert np.array_equal(got[name], want[name]), (
            f"{name}: reused differs from fresh by up to "
            f"{np.max(np.abs(got[name] - want[name])):.3g}")
    # The observed data of the result are the second file's, not the template's.
    assert np.array_equal(np.asarray(tree["observed_data"]["obs_column"]),
                          np.asarray(fresh_tree["observed_data"]["obs_column"]))


def test_reuse_serves_the_new_datas_start_and_frames(tmp_path):
    path = datasets.tripod(tmp_path)
    template, _ = reuse.compiled_spec(build_model([load_dataset(path)]))
    second = build_model([_scaled(path, tmp_path, "tilt_deg", 1.1, "t2.csv")])
    reused, _ = reuse.compiled_spec(second)
    assert reused.model is template.model
    assert reused.initvals == second.initvals and reused.observed is second.observed


def test_only_the_observed_values_may_differ(tmp_path):
    path = datasets.column_heights(tmp_path)
    ds = load_dataset(path)
    cm = reuse.compile_model(build_model([ds]))
    assert reuse.same_structure(cm, build_model([_scaled(path, tmp_path, "force_N", 1.1,
                                                         "f.csv")]))
    # the heights are data too (Builder.covariate): other heights are the same structure
    assert reuse.same_structure(cm, build_model([_scaled(path, tmp_path, "height_mm", 1.01,
                                                         "h.csv")]))
    others = {
        "a parameter more (the velocity varies: b)": build_model([load_dataset(
            datasets.column_velocity(tmp_path))]),
        "a prior": build_model([ds], priors=dict([parse_prior(
            "K=TruncatedNormal(mu=1.0, sigma=0.05, lower=0)")])),
        "a fixed value": build_model([ds], fixed={"K": 1.0}),
        "another scene": build_model([load_dataset(datasets.tripod(tmp_path))]),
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
    template, fn = reuse.compiled_spec(build_model(first, column_law="shared"))
    _draws(template, fn)
    faster = [_scaled(column, tmp_path, "velocity_um_s", 3.0, "fast.csv"), first[1]]
    taller = [_scaled(column, tmp_path, "height_mm", 1.2, "tall.csv"), first[1]]
    other_ref = PAPER.with_values(v_ref_um_s=100.0)
    for what, spec in {"other velocities": lambda: build_model(faster, column_law="shared"),
                       "other heights": lambda: build_model(taller, column_law="shared"),
                       "V_ref = 100": lambda: build_model(first, column_law="shared",
                                                          constants=other_ref)}.items():
        reused, reused_fn = reuse.compiled_spec(spec())
        assert reused.model is template.model and reused_fn is fn, f"{what}: not reused"
        got, _ = _draws(reused, reused_fn)
        want, _ = _draws(spec())
        for name in want:
            assert np.array_equal(got[name], want[name]), (
                f"{what}, {name}: reused differs from fresh by up to "
                f"{np.max(np.abs(got[name] - want[name])):.3g}")


def test_cache_keeps_the_most_recent_models_only(tmp_path, monkeypatch):
    monkeypatch.setattr(reuse, "MAX_MODELS", 1)  # each compile costs seconds: keep it short
    ds = load_dataset(datasets.tripod(tmp_path))  # the smallest model

    def spec(centre):  # another prior centre: a model of its own
        return build_model([ds], priors=dict([parse_prior(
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
    template, fn = reuse.compiled_spec(build_model([first]))
    _draws(template, fn)
    for name, what in (("second.csv", "other observations"),
                       ("third.csv", "another row steady")):
        ds = load_dataset(tmp_path / name)
        reused, reused_fn = reuse.compiled_spec(build_model([ds]))
        assert reused.model is template.model and reused_fn is fn, f"not reused: {what}"
        got, tree = _draws(reused, reused_fn)
        want, fresh_tree = _draws(build_model([ds]))
        for p in want:
            assert np.array_equal(got[p], want[p]), (
                f"{what}: {p} reused differs from fresh by up to "
                f"{np.max(np.abs(got[p] - want[p])):.3g}")
        assert np.array_equal(np.asarray(tree["posterior"]["mu_s_inverted"]),
                              np.asarray(fresh_tree["posterior"]["mu_s_inverted"])), \
            f"{what}: the reused model kept the template's inverted K·µs"
