"""Partial pooling fitted: recovery, shrinkage and its limits (``janssen fit --pool``).

Each fit is NUTS on simulated slider runs (2 chains, 500 draws after 500 tuning steps,
about 3-6 s each on two cores; the module about 30 s). The truth is stated in each test:
six runs whose levels are drawn from Normal(0.140, 0.008) with one shared b_slider =
0.02; a poor run of three rows beside five rich ones; six runs of one level.
"""

import json
import math

import numpy as np
import pandas as pd
import pytest
from helpers.datasets import write
from janssen.inference import cli
from janssen.inference.fitting import fit, result_json
from janssen.inference.loading import load_datasets
from janssen.inference.simulation import simulate

DRAWS = dict(draws=500, tune=500, chains=2, seed=3)

#: The population of the recovery test: levels Normal(0.140, 0.008), one b.
LEVEL_MEAN, LEVEL_SD, B = 0.140, 0.008, 0.02

#: Largest miss of a run's posterior mean from its truth, in posterior sds (the
#: project's rule, tests/inference/test_fit_recovery.py: six runs at a 94 % interval
#: each would miss one in three fits by chance).
MAX_MISS_SD = 3.0


#: The rich runs' velocities [µm/s], each three times: 24 rows.
VELOCITIES = np.logspace(-1, 2.5, 8)


def _runs(tmp_path, levels, *, noise=0.01, velocities=VELOCITIES, repeat=3, seed=0,
          prefix="run"):
    design = pd.DataFrame({"velocity_um_s": np.repeat(velocities, repeat)})
    return [write(tmp_path, f"{prefix}{i}.csv",
                  simulate("slider", design, params={"mu_ref_slider": level, "b_slider": B},
                           noise_rel=noise, seed=seed + i))
            for i, level in enumerate(levels)]


@pytest.fixture(scope="module")
def six_runs(tmp_path_factory):
    levels = np.random.default_rng(31).normal(LEVEL_MEAN, LEVEL_SD, 6)
    paths = _runs(tmp_path_factory.mktemp("six"), levels)
    return paths, levels, fit(load_datasets(paths), pool=["mu_ref_slider"], **DRAWS)


def test_population_and_runs_are_recovered(six_runs):
    paths, levels, result = six_runs
    s = result.summary
    # the population on the pooled (log) scale: median ≈ the mean for a 6 % spread, and
    # the sd of log µ ≈ 0.008/0.140
    truth = {"mu_ref_slider_pop_mean": LEVEL_MEAN, "mu_ref_slider_pop_sd": LEVEL_SD / LEVEL_MEAN}
    for name, value in truth.items():
        assert s[name]["ci_low"] <= value <= s[name]["ci_high"], (
            f"{name} = {value:.4g} not in its 94% interval [{s[name]['ci_low']:.4g}, "
            f"{s[name]['ci_high']:.4g}] (mean {s[name]['mean']:.4g})")
    misses = []
    for path, level in zip(paths, levels, strict=True):
        run = result.runs[path]["mu_ref_slider"]
        miss = (run["mean"] - level) / run["sd"]
        if abs(miss) > MAX_MISS_SD:
            misses.append(f"{path}: truth {level:.5f}, posterior {run['mean']:.5f} ± "
                          f"{run['sd']:.2g} (off by {miss:+.1f} sd)")
    assert not misses, "; ".join(misses)
    b = s["b_slider"]
    assert abs(b["mean"] - B) < MAX_MISS_SD * b["sd"], f"b_slider {b} against {B}"
    assert np.asarray(result.tree["posterior"]["b_slider"]).ndim == 2, "b_slider is shared"
    assert result.diagnostics["divergences"] == 0, result.diagnostics


def test_json_holds_the_population_and_each_run(six_runs):
    paths, _, result = six_runs
    out = json.loads(json.dumps(result_json(result)))
    assert {"mu_ref_slider_pop_mean", "mu_ref_slider_pop_sd", "b_slider"} <= set(
        out["parameters"])
    assert list(out["runs"]) == paths
    assert set(out["runs"][paths[0]]["mu_ref_slider"]) == {
        "mean", "sd", "ci_low", "ci_high", "ess_bulk", "r_hat"}
    assert out["pooling"]["mu_ref_slider"]["scale"] == "log"


def test_a_poor_run_is_shrunk_towards_the_population(tmp_path):
    """Five rich runs (24 rows) at 0.130-0.150 and one of three rows at V_ref, its truth
    0.158 (two population sds above the mean): its pooled level lies nearer the
    population mean than its own fit's, with a narrower interval (b and σ shared)."""
    rich = _runs(tmp_path, [0.130, 0.135, 0.140, 0.145, 0.150], noise=0.03)
    (poor,) = _runs(tmp_path, [0.158], noise=0.03, velocities=np.array([1.0]), seed=9,
                    prefix="poor")
    pooled = fit(load_datasets([*rich, poor]), pool=["mu_ref_slider"], **DRAWS)
    alone = fit(load_datasets([poor]), **DRAWS)
    centre = pooled.summary["mu_ref_slider_pop_mean"]["mean"]
    mine, own = pooled.runs[poor]["mu_ref_slider"], alone.summary["mu_ref_slider"]
    assert abs(mine["mean"] - centre) < abs(own["mean"] - centre), (
        f"pooled {mine['mean']:.4f}, own {own['mean']:.4f}, population {centre:.4f}: "
        f"moved by {abs(own['mean'] - centre) - abs(mine['mean'] - centre):+.4f} towards it")
    width = {w: s["ci_high"] - s["ci_low"] for w, s in (("pooled", mine), ("own", own))}
    assert width["pooled"] < width["own"], width
    assert pooled.diagnostics["divergences"] == 0, pooled.diagnostics


def test_identical_levels_give_the_shared_fit(tmp_path):
    """Six runs of one level 0.140: the pooled population median and the shared fit's
    level agree within their Monte Carlo errors (4 combined MCSE, sd/√ESS each), as do
    b and σ; the spread's posterior sits at its lower end (mean under 1 %)."""
    paths = _runs(tmp_path, [LEVEL_MEAN] * 6)
    datasets = load_datasets(paths)
    pooled = fit(datasets, pool=["mu_ref_slider"], **DRAWS)
    shared = fit(datasets, **DRAWS)
    for a, b in (("mu_ref_slider_pop_mean", "mu_ref_slider"), ("b_slider", "b_slider"),
                 ("sigma_slider", "sigma_slider")):
        p, q = pooled.summary[a], shared.summary[b]
        mcse = math.hypot(p["sd"] / math.sqrt(p["ess_bulk"]), q["sd"] / math.sqrt(q["ess_bulk"]))
        assert abs(p["mean"] - q["mean"]) < 4 * mcse + 0.1 * q["sd"], (
            f"{a} {p['mean']:.6g} against {b} {q['mean']:.6g}: differ by "
            f"{abs(p['mean'] - q['mean']) / mcse:.1f} MCSE")
    assert pooled.summary["mu_ref_slider_pop_sd"]["mean"] < 0.01, pooled.summary


def test_command_line_refusals_and_check(tmp_path, capsys):
    paths = _runs(tmp_path, [0.14, 0.15], velocities=np.array([1.0, 10.0]), repeat=2)
    assert cli.main(["fit", paths[0], "--pool", "mu_ref_slider"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "one run holds it" in err, err
    assert cli.main(["fit", *paths, "--compare"]) == 2
    assert "give --pool NAME" in capsys.readouterr().err
    assert cli.main(["fit", *paths, "--pool", "mu_d_ref"]) == 2
    assert "not a parameter of this model" in capsys.readouterr().err
    assert cli.main(["check", *paths, "--pool", "mu_ref_slider"]) == 0
    out = capsys.readouterr().out
    assert "pooled: mu_ref_slider over 2 runs" in out and "4 rows, centred" in out, out


@pytest.mark.parametrize("pooled", ["mu_d_ref", "K"])
def test_column_runs_recover_each_runs_product(tmp_path, pooled):
    """Four column runs (30 rows, K = 1.08, µ = 0.100, 0.110, 0.120, 0.105): the forces
    see K·µ only, so pooling µ or K must recover each run's product K·µ_r (within 3
    posterior sds), whichever carries the run-to-run variation."""
    design = pd.DataFrame({"height_mm": np.tile(np.linspace(10, 150, 15), 2),
                           "direction": np.repeat([1, -1], 15)})
    levels = [0.100, 0.110, 0.120, 0.105]
    paths = [write(tmp_path, f"col{i}.csv",
                   simulate("column", design, params={"K": 1.08, "mu_d_ref": m},
                            noise_rel=0.005, seed=i)) for i, m in enumerate(levels)]
    result = fit(load_datasets(paths), pool=[pooled], **DRAWS)
    post = result.tree["posterior"]
    runs = np.asarray(post[pooled], float).reshape(-1, 4)
    other = np.asarray(post["mu_d_ref" if pooled == "K" else "K"], float).reshape(-1, 1)
    products = runs * other
    misses = [f"run {i}: K·µ {1.08 * m:.4f} against {p.mean():.4f} ± {p.std():.2g}"
              for i, (m, p) in enumerate(zip(levels, products.T, strict=True))
              if abs(p.mean() - 1.08 * m) > MAX_MISS_SD * p.std()]
    assert not misses, "; ".join(misses)
    assert result.diagnostics["divergences"] == 0, result.diagnostics


@pytest.mark.slow
def test_stickslip_runs_pool_mu_s0(tmp_path):
    """Three column stick-slip runs of the bundled design (32 rows; K = 1.08, βs = 0.018,
    F_min level 6.5 N shared; µs0 = 0.120, 0.125, 0.132): each run's K·µs0 within 3
    posterior sds, βs shared, 0 divergences (about 25 s: the stick-slip model compiles)."""
    # the bundled design (data/designs), read as janssen simulate reads it
    from janssen.data import DATA_DIR
    from janssen.inference.simulation import read_design

    design = read_design(DATA_DIR / "designs" / "stickslip.csv")
    levels = [0.120, 0.125, 0.132]
    paths = []
    for i, m in enumerate(levels):
        table = simulate("stickslip", design, params={"K": 1.08, "mu_s0": m, "beta_s": 0.018,
                                                      "f_min": 6.5, "sigma_f_min": 0.2},
                         noise_rel=0.005, seed=i + 1)
        paths.append(write(tmp_path, f"ss{i}.csv", table))
    result = fit(load_datasets(paths), pool=["mu_s0"], **DRAWS)
    post = result.tree["posterior"]
    products = np.asarray(post["mu_s0"], float).reshape(-1, 3) * np.asarray(
        post["K"], float).reshape(-1, 1)
    misses = [f"run {i}: K·µs0 {1.08 * m:.4f} against {p.mean():.4f} ± {p.std():.2g}"
              for i, (m, p) in enumerate(zip(levels, products.T, strict=True))
              if abs(p.mean() - 1.08 * m) > MAX_MISS_SD * p.std()]
    assert not misses, "; ".join(misses)
    assert np.asarray(post["beta_s"]).ndim == 2, "beta_s is shared"
    assert result.diagnostics["divergences"] == 0, result.diagnostics


@pytest.mark.slow
def test_spring_slider_runs_pool_mu_s0_slider(tmp_path):
    """Three runs of the bundled slider-on-a-spring design (24 cycles each, k = 168 N/m,
    F_N = 0.3 N; βs 0.03 shared; µs0 = 0.400, 0.386, 0.386, 1 % scatter): each run's µs0
    within 3 posterior sds of its truth, the population median within its interval, βs
    shared (about 25 s: the slider's stick-time Ops compile; in CI's slow list)."""
    from janssen.data import DATA_DIR
    from janssen.inference.simulation import read_design

    design = read_design(DATA_DIR / "designs" / "slider_stickslip.csv")
    levels = [0.400, 0.386, 0.386]
    paths = [write(tmp_path, f"spring{i}.csv",
                   simulate("slider_stickslip", design,
                            params={"mu_s0_slider": m, "beta_s_slider": 0.03},
                            noise_rel=0.01, seed=20 + i)) for i, m in enumerate(levels)]
    result = fit(load_datasets(paths), pool=["mu_s0_slider"], **DRAWS)
    post = result.tree["posterior"]
    runs = np.asarray(post["mu_s0_slider"], float).reshape(-1, 3)
    misses = [f"run {i}: µs0 {m:.4f} against {r.mean():.4f} ± {r.std():.2g}"
              for i, (m, r) in enumerate(zip(levels, runs.T, strict=True))
              if abs(r.mean() - m) > MAX_MISS_SD * r.std()]
    assert not misses, "; ".join(misses)
    s = result.summary["mu_s0_slider_pop_mean"]
    assert s["ci_low"] <= np.exp(np.mean(np.log(levels))) <= s["ci_high"], s
    assert np.asarray(post["beta_s_slider"]).ndim == 2, "beta_s_slider is shared"
    assert set(result.runs) == {str(p) for p in paths}, result.runs
    # the figures of a pooled spring slider (its aging band read a vector of levels)
    from janssen.inference.fitting import write_outputs

    write_outputs(result, tmp_path / "out")
    written = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"slider_stickslip.png", "runs_mu_s0_slider.png", "runs.csv"} <= written, written


def test_the_population_spread_prior_is_the_users_to_set(tmp_path, capsys):
    """``--prior NAME_pop_sd=...`` reaches the model (and ``check`` says so); refused in
    one line without ``--pool NAME`` or with a prior of negative support."""
    paths = _runs(tmp_path, [0.14, 0.15], velocities=np.array([1.0, 10.0]), repeat=2)
    narrow = "mu_ref_slider_pop_sd=HalfNormal(0.02)"
    assert cli.main(["check", *paths, "--pool", "mu_ref_slider", "--prior", narrow]) == 0
    assert "mu_ref_slider_pop_sd ~ HalfNormal(sigma=0.02): set by --prior" in \
        capsys.readouterr().out
    for args, says in ((["--prior", narrow], "is not pooled (give --pool mu_ref_slider)"),
                       (["--pool", "mu_ref_slider", "--prior",
                         "mu_ref_slider_pop_sd=Normal(0, 1)"], "positive support")):
        assert cli.main(["fit", *paths, *args]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and says in err, err
    from janssen.inference.fitting import parse_priors
    from janssen.models.scenes import build_model

    spec = build_model(load_datasets(paths), priors=parse_priors([narrow]),
                       pool=["mu_ref_slider"])
    assert str(spec.priors["mu_ref_slider_pop_sd"]) == "HalfNormal(sigma=0.02)", spec.priors
