"""Simulation-based calibration (``janssen sbc``) and the reproducibility of fits.

The default suite runs a small SBC of the cheapest scene (the tripod: two
parameters; 40 simulations with NUTS, one chain, L = 39 rank draws; ~25 s on
two cores) and checks that its ranks pass the uniformity test, that the
same simulations come out identical on a local process pool and on a Dask
cluster, that fits are reproducible in this process and in another, that
rejected draws are counted, and ``janssen sbc`` end to end. About 60 s.

The full SBC of every scene (100 simulations each, NUTS, L = 99, seed 0) is
marked ``slow`` (``pytest -m slow -k full_sbc``, ~20 min on two cores); it
is the command line

    janssen sbc SCENE --sims 100 --workers 2 --out sbc-SCENE

for SCENE in tripod, column, slider, static_janssen, static, stickslip:
1.5, 1.5, 2.5, 3.5, 4 and 6 min on two idle cores. ``stickslip_transition`` (the
design with rows on both sides of V_c = 4.39 µm/s; each row's regime drawn from the
strength scatter) at 200: 440 s on a loaded two-core machine (seed 0: smallest p
0.169, f_min; 14 prior draws and 59 simulated datasets redrawn, 0 failed).
"""

import json
import math
import multiprocessing
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from janssen.data import path as data_path
from janssen.inference.errors import UsageError
from janssen.inference.validation import calibration as cal
from janssen.models.constants import PAPER

SMALL = dict(engine="nuts", rank_draws=39, thin=5, tune=150, seed=7)


def comparable(record):
    """A simulation record without its wall times (the only entries that may differ)."""
    return {k: v for k, v in record.items() if k != "timing"}


@pytest.fixture(scope="module")
def small_sbc():
    return cal.run_sbc("tripod", sims=40, **SMALL)


def test_small_sbc_of_the_tripod_is_calibrated(small_sbc):
    r = small_sbc
    assert r["completed"] == 40, r["failed"]
    assert list(r["parameters"]) == ["mu_s_static", "sigma_tilt"]
    for name, s in r["parameters"].items():
        assert s["p_value"] > 0.01, f"{name}: ranks not uniform, p = {s['p_value']:.3g}"
        assert s["p_value_chi2"] > 0.01, f"{name}: chi2 p = {s['p_value_chi2']:.3g}"
        # Binomial(40, 0.94): below 30 has probability < 1e-3
        assert s["coverage_94"] >= 0.75, f"{name}: 94 % intervals cover {s['coverage_94']}"
        assert s["coverage"] == s["coverage_94"]
    for rec in r["records"]:
        assert set(rec["rank"]) == {"mu_s_static", "sigma_tilt"}
        assert all(0 <= v <= SMALL["rank_draws"] for v in rec["rank"].values()), rec["rank"]
        assert rec["divergences"] == 0, rec


def test_json_has_the_contract_of_the_design(small_sbc):
    out = json.loads(json.dumps(cal.sbc_json(small_sbc)))
    assert out["scene"] == "tripod" and out["sims"] == 40
    for s in out["parameters"].values():
        assert {"p_value", "coverage"} <= set(s)
        assert 0 <= s["p_value"] <= 1 and 0 <= s["coverage"] <= 1
    assert "records" not in out
    assert set(out["rejected"]) == {"prior", "data"}


def test_table_and_figure(small_sbc, tmp_path):
    text = cal.format_sbc_table(small_sbc)
    assert "mu_s_static" in text and "cover 94%" in text and "Ranks" in text
    files = cal.write_sbc_outputs(small_sbc, tmp_path / "sbc")
    assert all(f.exists() for f in files), files
    import pandas as pd

    table = pd.read_csv(tmp_path / "sbc" / "simulations.csv")
    assert len(table) == 40 and "rank_mu_s_static" in table


def test_a_process_pool_gives_the_serial_results(small_sbc):
    parallel = cal.run_sbc("tripod", sims=4, workers=2, **SMALL)
    assert [comparable(r) for r in parallel["records"]] == \
        [comparable(r) for r in small_sbc["records"][:4]]


def _ar1_chain(rho, n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.empty(n)
    x[0] = rng.standard_normal()
    for t in range(1, n):
        x[t] = rho * x[t - 1] + math.sqrt(1 - rho**2) * rng.standard_normal()
    return x


@pytest.mark.parametrize("rho, thin, fits", [
    (0.0, "auto", [3]),        # independent draws: ESS ≈ 3L, the pilot is kept
    (0.6, "auto", [3, 6]),     # τ = 4: ESS ≈ 0.75 L; 1.3·3L/ESS asks for 6, where ESS ≈ 1.5 L
    (0.9, "auto", [3, 10]),    # τ = 19: ESS ≈ 3L/19, which would ask for 25: capped at 10
    (0.9, 5, [5]),             # a fixed thinning is used as given
])
def test_auto_thinning_keeps_the_pilot_only_when_its_ess_reaches_l(monkeypatch, rho, thin,
                                                                     fits):
    """The rule of :data:`calibration.AUTO_THIN` with the real ESS estimators on chains
    of known autocorrelation (the fits themselves replaced)."""
    calls = []

    def fake_fit(datasets, task, fit_seed, thin):
        calls.append(thin)
        return ["a"], {"a": _ar1_chain(rho, task.rank_draws * thin)}, {}

    monkeypatch.setattr(cal, "_fit_draws", fake_fit)
    task = cal.Task(designs=("tripod",), index=0, seed=0, rank_draws=99, thin=thin)
    names, draws, stats, used = cal._fit_thinned([], task, 1)
    assert calls == fits, f"rho {rho}, thin {thin}: fits at {calls}, want {fits}"
    assert used == fits[-1] and len(draws["a"]) == 99 * used
    if thin == "auto" and used < cal.AUTO_THIN[-1]:  # a kept fit met the rule
        assert stats["rank_ess"] >= 99, stats


@pytest.mark.parametrize("thin, ess, want", [
    (3, 98.0, 4),           # just short: 1.3·3·99/98 = 3.9, so 4
    (3, 99.0 * 0.9, 5),     # ceil(1.3·3/0.9) = 5
    (3, 30.0, 10),          # would ask for 13: capped
    (3, 0.0, 10),           # no information: the last thinning
    (3, float("nan"), 10),  # a stuck chain
    (9, 98.0, 10),          # at least one more, never past the cap
])
def test_the_refit_thinning_follows_the_pilots_ess_per_draw(thin, ess, want):
    got = cal._refit_thin(thin, ess, 99)
    assert got == want, f"thin {thin}, ESS {ess}: refit at {got}, want {want}"


def test_an_auto_thinned_sbc_records_its_thinning():
    r = cal.run_sbc("tripod", sims=6, engine="nuts", rank_draws=39, tune=150, seed=7,
                    workers=1)
    assert r["thin"] == "auto" and sum(r["thin_used"].values()) == r["completed"] == 6
    for rec in r["records"]:
        assert cal.AUTO_THIN[0] <= rec["thin"] <= cal.AUTO_THIN[-1], rec
        if rec["thin"] < cal.AUTO_THIN[-1]:  # a kept fit met the rule
            assert rec["rank_ess"] >= 39, rec
    assert "thin auto (" in cal.format_sbc_table(r)


@pytest.mark.parametrize("scene, k_prior", [("static_janssen", "weak"), ("column", "default")])
def test_truths_are_drawn_from_the_priors_the_fits_use(monkeypatch, scene, k_prior):
    """With a static Janssen file the model counts K once (the weak prior): the truths
    must come from that prior too (from the default one, SBC failed: p = 0.0004)."""
    from janssen.models.priors import DEFAULT_PRIORS, K_WEAK_PRIOR

    tasks = []
    monkeypatch.setattr(cal, "_map_local", lambda t, workers, tick: tasks.extend(t) or [])
    cal.run_sbc(scene, sims=2, workers=1)
    want = K_WEAK_PRIOR if k_prior == "weak" else DEFAULT_PRIORS["K"]
    assert dict(tasks[0].priors)["K"] == want, dict(tasks[0].priors)["K"]


def test_auto_workers_pay_only_for_enough_simulations():
    cpus = os.cpu_count() or 1
    assert cal.auto_workers(1) == cal.auto_workers(cal.SIMS_PER_WORKER - 1) == 1
    assert cal.auto_workers(60) == max(1, min(cpus, 60 // cal.SIMS_PER_WORKER))
    assert cal.run_sbc.__kwdefaults__["workers"] is None


def test_a_dask_cluster_gives_the_serial_results(small_sbc):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        result = cal.run_sbc("tripod", sims=3, scheduler=cluster.scheduler_address, **SMALL)
    assert [comparable(r) for r in result["records"]] == \
        [comparable(r) for r in small_sbc["records"][:3]]
    assert result["timing"]["scheduler"] == cluster.scheduler_address


def test_without_dask_the_scheduler_is_a_one_line_usage_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    with pytest.raises(UsageError) as err:
        cal.run_sbc("tripod", sims=1, scheduler="tcp://127.0.0.1:8786")
    assert "janssen[dask]" in str(err.value) and "\n" not in str(err.value)


def _fit_summary(engine):
    """A fit in whatever process runs this (module level: picklable for spawn)."""
    from janssen.inference.fitting import fit, load_inputs

    result = fit(load_inputs([data_path("tripod.csv")]), engine=engine, draws=150, tune=150,
                 chains=2, seed=19)
    return result.summary


def test_a_fit_is_reproducible_here_and_in_another_process():
    engines = ["nuts", "laplace"]
    here = [_fit_summary(e) for e in engines]
    assert [_fit_summary(e) for e in engines] == here, "the same inputs and seed differ"
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        there = list(pool.map(_fit_summary, engines))
    for engine, a, b in zip(engines, here, there, strict=True):
        assert a == b, f"{engine}: a fit in a spawned process differs from the same fit here"


_COLD_WARM_FIT = """
import json
from janssen.data import path
from janssen.inference.fitting import fit, load_inputs
result = fit(load_inputs([path("tripod.csv")]), engine="nuts", draws=100, tune=100, chains=1,
             seed=19, predictive=False)
print(json.dumps(result.summary))
"""


def test_a_cold_and_a_warm_compile_cache_give_the_same_bits(tmp_path):
    """Issue 15: compiled afresh and loaded from PyTensor's cache, one fit, the same floats.

    The first process compiles into an empty cache; the second loads every kernel
    from it. With Numba's fastmath on these differed by up to 1 ulp in logp and
    2e-8 relative in the summary; a warm cache on the test machine hid it.
    """
    env = {**os.environ, "PYTENSOR_FLAGS": f"base_compiledir={tmp_path / 'cache'}"}
    runs = [subprocess.run([sys.executable, "-c", _COLD_WARM_FIT], env=env, capture_output=True,
                           text=True, timeout=600) for _ in ("cold", "warm")]
    for run in runs:
        assert run.returncode == 0, run.stderr[-2000:]
    cold, warm = (json.loads(run.stdout.strip().splitlines()[-1]) for run in runs)
    assert cold == warm, f"cold-cache fit {cold} != warm-cache fit {warm}"


def test_importing_the_models_turns_off_numba_fastmath():
    """The flag behind issue 15 (see janssen.models.determinism), unless the user set it."""
    code = "import janssen.models, pytensor; print(pytensor.config.numba__fastmath)"
    env = {k: v for k, v in os.environ.items() if k != "PYTENSOR_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False"], out
    env["PYTENSOR_FLAGS"] = "numba__fastmath=True"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["True"], f"an explicit PYTENSOR_FLAGS choice was overridden: {out}"


def test_noise_is_the_models_own():
    """Forces: log-normal with sigma; slider µ: relative sd sigma·µ (models.scenes'
    slider likelihood, chosen by PSIS-LOO on the bundled slider files)."""
    designs, _ = cal._bundled(("column_height_16um", "slider_rh40"))
    column, slider = designs
    rng = np.random.default_rng(3)
    truth = {"K": 1.08, "mu_d_ref": 0.13, "sigma_column": 0.1, "mu_ref_slider": 0.1,
             "b_slider": 0.02, "sigma_slider": 0.1}
    exact = cal._simulate_table(column, {**truth, "sigma_column": 0.0}, rng, PAPER)
    noisy = cal._simulate_table(column, truth, rng, PAPER)
    log_res = np.log(noisy["force_N"] / exact["force_N"])
    assert 0.06 < np.std(log_res) < 0.14, np.std(log_res)
    exact = cal._simulate_table(slider, {**truth, "sigma_slider": 0.0}, rng, PAPER)
    mu = exact["mu"].to_numpy()
    res = np.stack([cal._simulate_table(slider, truth, rng, PAPER)["mu"].to_numpy() - mu
                    for _ in range(40)])
    rel = res / mu
    assert abs(np.std(rel) - 0.1) < 0.015, np.std(rel)
    # relative: the absolute spread grows with µ (0.08 to 0.14 here), in proportion
    low, high = mu <= np.quantile(mu, 1 / 3), mu >= np.quantile(mu, 2 / 3)
    ratio = res[:, high].std() / res[:, low].std()
    expected = mu[high].mean() / mu[low].mean()
    assert abs(ratio / expected - 1) < 0.25, (ratio, expected)


def test_prior_draws_outside_the_physics_are_redrawn_and_counted():
    """A wide prior on b_slider makes µ(V) negative at some velocity: simulate refuses."""
    from janssen.models.priors import Prior
    from janssen.models.scenes import held_parameters

    designs, bundled = cal._bundled(("slider_rh40",))
    held = held_parameters(bundled)
    priors = {"b_slider": Prior("Normal", {"mu": 0.0, "sigma": 0.2})}
    rejected = {"prior": {}, "data": {}}
    truth, datasets, attempts = cal._draw_data(designs, held, priors, PAPER,
                                               cal._seeds(5, 0, ("x",))[:2], rejected)
    assert truth is not None and attempts > 1, (attempts, rejected)
    assert sum(rejected["prior"].values()) == attempts - 1 - sum(rejected["data"].values())
    assert any("not positive" in reason for reason in rejected["prior"]), rejected
    v = datasets[0].values("velocity_um_s")
    assert np.all(truth["mu_ref_slider"] + truth["b_slider"] * np.log10(v) > 0)


def test_data_that_hold_other_parameters_are_redrawn_and_counted(monkeypatch):
    """µs(t) below µd at every t: the column never sticks, so its data hold no βs."""
    from janssen.models.priors import Prior
    from janssen.models.scenes import held_parameters

    monkeypatch.setattr(cal, "MAX_ATTEMPTS", 6)
    designs, bundled = cal._bundled(("stickslip",))
    held = held_parameters(bundled)
    # F_min near the bundled level: a low one (its wide default prior reaches 0) would
    # let even µs0 = 0.03 stick
    priors = {"mu_s0": Prior("TruncatedNormal", {"mu": 0.03, "sigma": 0.005, "lower": 0.0}),
              "beta_s": Prior("HalfNormal", {"sigma": 0.001}),
              "f_min": Prior("TruncatedNormal", {"mu": 6.92, "sigma": 0.1, "lower": 0.0})}
    rejected = {"prior": {}, "data": {}}
    truth, _, attempts = cal._draw_data(designs, held, priors, PAPER,
                                        cal._seeds(5, 0, ("x",))[:2], rejected)
    assert truth is None and attempts == cal.MAX_ATTEMPTS
    # no stick-slip row (no βs, F_min slope or F_min noise), or rows at one velocity only
    assert sum(rejected["data"].values()) == cal.MAX_ATTEMPTS, rejected
    # (a noisy F_max at or below F_min is the other reason a draw's data are refused)
    assert any(key.startswith("the model of the data holds no beta_s")
               for key in rejected["data"]), rejected


def test_a_failed_simulation_is_recorded_not_raised(monkeypatch):
    from janssen.models.priors import Prior

    monkeypatch.setattr(cal, "MAX_ATTEMPTS", 3)
    priors = (("beta_s", Prior("HalfNormal", {"sigma": 0.001})),
              ("mu_s0", Prior("TruncatedNormal", {"mu": 0.03, "sigma": 0.005, "lower": 0.0})),
              ("f_min", Prior("TruncatedNormal", {"mu": 6.92, "sigma": 0.1, "lower": 0.0})))
    record = cal.simulate_once(cal.Task(designs=("stickslip",), index=0, seed=1,
                                        priors=priors))
    assert "no usable dataset" in record["error"] and "rank" not in record


def test_fractional_ranks_are_uniform_and_reproducible():
    ranks = np.random.default_rng(0).integers(0, 100, size=(4000, 1))
    u = cal.fractional_ranks(ranks, rank_draws=99, seed=3)
    assert np.array_equal(u, cal.fractional_ranks(ranks, rank_draws=99, seed=3))
    assert np.all((u > 0) & (u < 1))
    assert np.all(np.floor(u * 100) == ranks)  # the jitter stays inside the rank's bin
    assert abs(np.mean(u) - 0.5) < 0.02


def test_the_uniformity_test_rejects_biased_ranks():
    """Ranks piled at the top (posterior biased low) give a tiny p-value."""
    records = [{"rank": {"x": int(r)}, "in_50": {"x": False}, "in_94": {"x": True}}
               for r in np.random.default_rng(1).integers(70, 100, size=60)]
    p = cal.rank_tests(records, ["x"], rank_draws=99, seed=0)["x"]
    assert p["p_value"] < 1e-4 and p["p_value_chi2"] < 1e-4, p
    assert math.isclose(p["coverage_50"], 0.0) and math.isclose(p["coverage"], 1.0)


@pytest.mark.parametrize("args, needle", [
    (["nosuch"], "unknown scene 'nosuch'"),
    (["tripod", "--sims", "0"], "--sims must be at least 1"),
    (["tripod", "--workers", "0"], "--workers must be at least 1"),
    (["tripod", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
])
def test_bad_sbc_options_are_one_line_exit_2(args, needle, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "sbc", *args,
                           "--out", str(tmp_path / "out")], capture_output=True, text=True,
                          timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert needle in lines[0]
    assert not (tmp_path / "out").exists()


def test_janssen_sbc_end_to_end(tmp_path):
    out = tmp_path / "sbc"
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "sbc", "tripod",
                           "--sims", "2", "--engine", "laplace", "--seed", "4", "--json",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["scene"] == "tripod" and result["sims"] == 2 and result["engine"] == "laplace"
    assert set(result["parameters"]) == {"mu_s_static", "sigma_tilt"}
    assert {p.name for p in out.iterdir()} == {"sbc.json", "simulations.csv", "sbc_ecdf.png"}


FULL_SCENES = ["tripod", "column", "slider", "static_janssen", "static", "stickslip",
               "slider_stickslip", "stickslip_transition"]


@pytest.mark.slow
@pytest.mark.parametrize("scene", FULL_SCENES)
def test_full_sbc(scene, tmp_path):
    """200 simulations with NUTS (L = 99) on two workers: every parameter calibrated.

    200, not 100: at 100 the slider's seed-0 datasets put mu_ref_slider's ECDF p at
    0.065 (PyMC's sampler), 0.016 (ours) and 0.0026 (ours warm-started by the NumPy
    BFGS, whose mode equals SciPy's to 1e-8), against 0.01/3: the same 100 datasets at
    the Bonferroni edge, moved across it by the chains' last bits. Pooled over seeds
    0–3 (400 simulations) the scene gives p = 0.13 (χ²) and 0.14 (KS), and seed 0 at
    200 gives 0.074. More simulations also make a real miscalibration's p smaller.
    With SciPy's BFGS back (the NumPy one removed) seed 0 at 100 gives 0.016 again
    (b_slider 0.057, sigma_slider 0.099); our sampler agrees with PyMC's own on the
    project's models at equal settings (test_sampler_reference.py), and no cause beyond
    the chains' Monte Carlo scatter at the Bonferroni edge was found."""
    result = cal.run_sbc(scene, sims=200, workers=2)
    cal.write_sbc_outputs(result, tmp_path / scene)
    assert result["completed"] >= 190, result["failed"]
    alpha = 0.01 / len(result["parameters"])
    for name, s in result["parameters"].items():
        assert s["p_value"] > alpha, f"{scene} {name}: ranks not uniform, p = {s['p_value']:.3g}"
        assert 0.86 <= s["coverage_94"] <= 1.0, f"{scene} {name}: 94 % coverage " \
                                                f"{s['coverage_94']}"
