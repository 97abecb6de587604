"""The run plan of ``--pool`` and its population priors (no sampling; milliseconds).

What is checked: each row's run (a file, a ``run`` column, a run shared by files), the
refusals (one run, a name the model does not hold or cannot pool, a parameter only one
run's scene has, ``K`` beside a pooled product), the centred/non-centred split by rows,
the built model's vector of run values, and the prior predictive of the population
spreads: what run-to-run spreads the priors imply (the README's reason for each).
"""

import numpy as np
import pandas as pd
import pytest
from helpers import datasets as sd
from janssen.inference.loading import load_datasets
from janssen.models.constants import PAPER
from janssen.models.pool_centring import centred_by_precision
from janssen.models.pooling import CENTRED_MIN_ROWS, plan_pooling, run_labels
from janssen.models.priors import POP_SD_PRIORS
from janssen.models.scenes import PRODUCTS, build_model, held_parameters


def _plan(datasets, names, **kw):
    return plan_pooling(datasets, names, held_parameters(datasets), products=tuple(PRODUCTS),
                        **kw)


@pytest.fixture(scope="module")
def sliders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sliders")
    return load_datasets([sd.slider(tmp, seed=i, name=f"s{i}.csv") for i in range(3)])


def test_each_file_is_a_run_and_a_run_column_splits_a_file(sliders, tmp_path):
    plan = _plan(sliders, ["mu_ref_slider"])
    assert plan.labels == tuple(str(ds.path) for ds in sliders)
    assert plan.rows["slider"].tolist() == sum(([i] * ds.n_rows for i, ds in
                                                enumerate(sliders)), [])
    frame = pd.read_csv(sliders[0].path)
    frame["run"] = np.where(np.arange(len(frame)) < 8, "day1", "day2")
    frame.loc[3, "run"] = ""  # an empty cell: the file's own run
    (path := tmp_path / "days.csv").write_text(frame.to_csv(index=False))
    (ds,) = load_datasets([path])
    labels = run_labels(ds)
    assert labels[0] == "day1" and labels[-1] == "day2" and labels[3] == str(path)
    assert _plan([ds], ["mu_ref_slider"]).labels == ("day1", str(path), "day2")


def test_centred_where_a_run_has_many_rows(sliders, tmp_path):
    frame = pd.read_csv(sliders[0].path).iloc[:3]
    (path := tmp_path / "poor.csv").write_text(frame.to_csv(index=False))
    datasets = [*sliders, *load_datasets([path])]
    plan = _plan(datasets, ["mu_ref_slider"])
    assert sliders[0].n_rows >= CENTRED_MIN_ROWS > 3
    assert plan.centred["mu_ref_slider"].tolist() == [True, True, True, False]


@pytest.mark.parametrize("spread, expected", [(0.0, False), (0.06, True)])
def test_levels_are_centred_where_the_rows_pin_them(spread, expected):
    """Six runs of 24 rows, 1 % relative scatter (se of a level 0.002 on log µ): runs
    spread by 6 % are centred, runs of one level (τ̂ = 0) non-centred; a run of one row
    beside rich ones spread by 6 % at 20 % scatter is not pinned (se 0.2 > τ̂)."""
    rng = np.random.default_rng(5)
    runs = np.repeat(np.arange(6), 24)
    v = np.tile(np.logspace(-1, 2, 24), 6)
    level = 0.14 * np.exp(spread * rng.standard_normal(6))
    mu = (level[runs] + 0.02 * np.log10(v)) * np.exp(0.01 * rng.standard_normal(runs.size))
    frame = pd.DataFrame({"velocity_um_s": v, "mu": mu})
    assert centred_by_precision("slider", frame, runs, range(6), PAPER).tolist() == \
        [expected] * 6
    noisy = frame.assign(mu=frame["mu"] * np.exp(0.2 * rng.standard_normal(runs.size)))
    keep = (runs < 5) | (np.arange(runs.size) == runs.size - 1)
    decided = centred_by_precision("slider", noisy[keep].reset_index(drop=True), runs[keep],
                                   range(6), PAPER)
    assert not decided[-1], decided
    assert centred_by_precision("stickslip", frame, runs, range(6), PAPER) is None


@pytest.mark.parametrize("names, message", [
    (["K"], "--pool K: not a parameter of this model"),
    (["f_min"], "--pool f_min: not a parameter of this model"),
])
def test_names_the_model_does_not_hold_are_refused(sliders, names, message):
    with pytest.raises(ValueError, match=message):
        _plan(sliders, names)


def test_one_run_and_other_scenes_runs_are_refused(sliders, tmp_path):
    with pytest.raises(ValueError, match=r"one run holds it .*pooling needs two or more "
                                         r"\(give several files, or a run column\)"):
        _plan(sliders[:1], ["mu_ref_slider"])
    column = load_datasets([sd.column_heights(tmp_path)])
    mixed = [*column, *sliders]
    with pytest.raises(ValueError, match="one run holds it .* hold no column rows"):
        _plan(mixed, ["mu_d_ref"])
    # the slider level is shared by the slider runs only: pooled over those three
    plan = _plan(mixed, ["mu_ref_slider"])
    assert plan.run_labels("mu_ref_slider") == [str(ds.path) for ds in sliders]


def test_not_poolable_fixed_and_k_beside_a_product_are_refused(tmp_path):
    columns = load_datasets([sd.column_heights(tmp_path, seed=s, name=f"c{s}.csv")
                             for s in (1, 2)])
    held = held_parameters(columns)
    assert "K" in held and "mu_d_ref" in held
    with pytest.raises(ValueError, match="--pool K with mu_d_ref: the forces see only"):
        _plan(columns, ["K", "mu_d_ref"])
    with pytest.raises(ValueError, match="--pool mu_d_ref and --set mu_d_ref"):
        _plan(columns, ["mu_d_ref"], fixed={"mu_d_ref"})
    assert _plan(columns, ["K"]).runs_of["K"] == (0, 1)


def test_the_built_model_holds_one_value_per_run(sliders):
    spec = build_model(sliders, pool=["mu_ref_slider"])
    names = {rv.name for rv in spec.model.free_RVs}
    # three runs of one level (the fixture's): non-centred, one η per run
    assert {"mu_ref_slider_pop_mean", "mu_ref_slider_pop_sd", "mu_ref_slider_run_eta",
            "b_slider", "sigma_slider"} <= names
    assert spec.model["mu_ref_slider_run_eta"].type.shape == (3,)
    assert spec.model["mu_ref_slider"].type.shape == (3,)
    assert "mu_ref_slider" not in spec.parameters
    assert spec.parameters[:2] == ["mu_ref_slider_pop_mean", "mu_ref_slider_pop_sd"]
    none = build_model(sliders, pool=["mu_ref_slider"], pool_mode="none")
    assert {rv.name for rv in none.model.free_RVs} == {"mu_ref_slider", "b_slider",
                                                       "sigma_slider"}


def test_prior_predictive_of_the_population_spreads():
    """What run-to-run spreads the priors imply: for six runs, the spread of the levels
    (sd of log µ) is under 20 % (what a lab would find surprising, POP_SD_RATIONALE) in
    at least 90 % of prior draws, and over 1 % in at least half (the prior allows the
    ordinary few per cent); K's under 10 %, the noise's factor under 2 likewise."""
    rng = np.random.default_rng(0)
    n = 20000

    def spread_of_six(prior):
        s = np.abs(rng.normal(0.0, prior.args["sigma"], n))
        return np.std(s[:, None] * rng.standard_normal((n, 6)), axis=1, ddof=1)

    level = spread_of_six(POP_SD_PRIORS["mu_ref_slider"])
    k = spread_of_six(POP_SD_PRIORS["K"])
    noise = spread_of_six(POP_SD_PRIORS["noise"])
    quantiles = {what: np.quantile(v, [0.5, 0.9]) for what, v in
                 (("level", level), ("K", k), ("noise", noise))}
    print({w: np.round(q, 3).tolist() for w, q in quantiles.items()})
    assert quantiles["level"][1] < 0.2 and quantiles["level"][0] > 0.01, quantiles
    assert quantiles["K"][1] < 0.1, quantiles
    assert quantiles["noise"][1] < np.log(2.0), quantiles
