"""Simulation-based calibration of a pooled model (``janssen sbc slider_pooled``).

The scene :data:`POOLED_SBC_SCENES` names: :data:`RUNS` slider runs of one bundled design
(``data/designs/slider_dry.csv``, 20 rows from 0.1 to 100 µm/s), the level
``mu_ref_slider`` pooled. Each simulation draws the population and the shared
parameters from the priors the fit uses (``mu_ref_slider_pop_mean`` from
``mu_ref_slider``'s prior, ``mu_ref_slider_pop_sd`` from its half-normal,
:data:`janssen.models.priors.POP_SD_PRIORS`; ``b_slider`` and ``sigma_slider`` from
theirs), one level per run ``pop_mean·exp(pop_sd·z_r)``, then each run's µ at the
design's velocities with the model's relative noise ``µ·(1 + σ·z)``; the runs are
written as CSV files, read back as a user's would be and fitted with ``--pool
mu_ref_slider``. The ranked parameters are the population's two, the shared ones and
each run's level (``mu_ref_slider[run1]``...), tested by the rank statistics of
:func:`.calibration.rank_tests`.

Rejected draws, as in :mod:`.calibration`: a prior draw that makes µ non-positive at a
design velocity (``simulate`` refuses it: a condition on θ) and data the loader refuses
(µ ≥ 2: a condition on the data) are redrawn and counted. Fixed thinning
(:data:`POOLED_THIN`: each fit draws L·POOLED_THIN in one chain, every POOLED_THIN-th
ranked), not the scene SBC's ESS-driven one.
"""

import re
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
from janssen.data import DATA_DIR
from janssen.models.constants import PAPER
from janssen.models.priors import pop_sd_prior, prior_for
from janssen.models.scenes import build_model, held_parameters

from ..engines import quiet_pymc, run_engine
from ..errors import InputError
from ..loading import load_dataset
from ..reuse import compiled_spec
from ..simulation import PARAMETERS, read_design, simulate
from .ranks import rank_record

__all__ = ["POOLED_SBC_SCENES", "RUNS", "POOLED_THIN", "POOLED_MAX_ATTEMPTS", "pooled_names",
           "simulate_pooled_once"]

#: Pooled scene → (bundled design, pooled parameters).
POOLED_SBC_SCENES = {"slider_pooled": ("slider_dry", ("mu_ref_slider",))}
#: Runs per simulation.
RUNS = 4
#: Draws per ranked draw (NUTS draws are autocorrelated; Talts et al. §5.1).
POOLED_THIN = 3
#: Rejected prior draws or datasets after which a simulation counts as failed.
POOLED_MAX_ATTEMPTS = 50


def _run_labels():
    return [f"run{r + 1}" for r in range(RUNS)]


def pooled_names(scene, held) -> list:
    """The ranked names: each pooled name's population, the shared ones, each run's."""
    _, pool = POOLED_SBC_SCENES[scene]
    names = []
    for name in held:
        names += [f"{name}_pop_mean", f"{name}_pop_sd"] if name in pool else [name]
    return names + [f"{name}[{run}]" for name in pool for run in _run_labels()]


def _prior_draws(held, pool, priors, rng):
    """Generator of prior draws ``{name: value}`` of the held names and the population
    spreads: :data:`POOLED_MAX_ATTEMPTS` of each in one call of PyMC's sampler (``pm.draw``
    compiles on every call, ~0.4 s)."""
    # PyMC's draws of the priors (a worker has imported it with the engines)
    import pymc as pm

    dists = {n: prior_for(n, priors).pymc_dist() for n in held}
    dists.update({f"{n}_pop_sd": priors.get(f"{n}_pop_sd", pop_sd_prior(n)[0]).pymc_dist()
                  for n in pool})
    values = pm.draw(list(dists.values()), draws=POOLED_MAX_ATTEMPTS, random_seed=rng)
    for i in range(POOLED_MAX_ATTEMPTS):
        yield {n: float(v[i]) for n, v in zip(dists, values, strict=True)}


def _with_runs(truth, pool, rng):
    """``truth`` with the population's median named and one level per run drawn."""
    truth = dict(truth)
    for n in pool:
        truth[f"{n}_pop_mean"] = truth.pop(n)
        z = rng.standard_normal(RUNS)
        levels = truth[f"{n}_pop_mean"] * np.exp(truth[f"{n}_pop_sd"] * z)
        truth.update({f"{n}[{run}]": float(v) for run, v in zip(_run_labels(), levels,
                                                                 strict=True)})
    return truth


def _run_tables(design, truth, pool, rng):
    """The runs' tables at ``truth``: µ with the model's relative noise ``µ·(1 + σ·z)``."""
    tables = []
    for run in _run_labels():
        # a slope the model does not hold (c_rh_slider at one RH) is 0, as in .calibration
        params = {n: truth.get(n, 0.0) for n in PARAMETERS}
        params.update({n: truth[f"{n}[{run}]"] for n in pool})
        table = simulate("slider", design, params=params, noise_rel=0.0)
        table["mu"] = table["mu"] * (1.0 + truth["sigma_slider"] * rng.standard_normal(
            len(table)))
        tables.append((run, table))
    return tables


def _read_back(tables, folder):
    """The tables written as a user's CSV files and loaded as theirs would be."""
    datasets = []
    for run, table in tables:
        path = Path(folder) / f"{run}.csv"
        table.to_csv(path, index=False, lineterminator="\n")
        datasets.append(load_dataset(path))
    return datasets


def _count(rejected, kind, err):
    """Count a rejection by its rule without the numbers (so that reasons add up)."""
    rule = re.sub(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", err.rule, flags=re.I)
    key = f"{err.column}: {rule}" if err.column else rule
    rejected[kind][key] = rejected[kind].get(key, 0) + 1


def _draw_data(task, held, pool, design, rejected, folder):
    """Truth and datasets, redrawn until usable (rejections counted by kind)."""
    entropy = [task.seed, zlib.crc32(task.pooled.encode())]
    rng = np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(task.index, 0)))
    draws = _prior_draws(held, pool, dict(task.priors), rng)
    for attempt in range(1, POOLED_MAX_ATTEMPTS + 1):
        truth = _with_runs(next(draws), pool, rng)
        try:
            tables = _run_tables(design, truth, pool, rng)
        except InputError as err:  # µ ≤ 0 at a design velocity: the prior outside physics
            _count(rejected, "prior", err)
            continue
        try:
            datasets = _read_back(tables, folder)
        except InputError as err:  # a table no user's file could hold (µ ≥ 2)
            _count(rejected, "data", err)
            continue
        if held_parameters(datasets) != held:
            rejected["data"]["another model"] = rejected["data"].get("another model", 0) + 1
            continue
        return truth, datasets, attempt
    return None, None, POOLED_MAX_ATTEMPTS


def _fit(datasets, pool, task):
    """Posterior draws ``{name: 1-d array}`` of the ranked names, and the divergences."""
    spec = build_model(datasets, priors=dict(task.priors), constants=task.constants or PAPER,
                       observed_as_data=True, pool=pool)
    spec, fn = compiled_spec(spec)
    fit_seed = int(np.random.SeedSequence([task.seed, 0x9001], spawn_key=(task.index,))
                   .generate_state(1)[0])
    tree, timing = run_engine(spec.model, engine=task.engine, draws=task.rank_draws * POOLED_THIN,
                              tune=task.tune, chains=1, seed=fit_seed,
                              initvals=spec.chain_initvals(1, fit_seed), fn=fn)
    post = tree["posterior"]
    draws = {n: np.asarray(post[n]).ravel() for n in spec.parameters}
    for n in pool:
        values = np.asarray(post[n]).reshape(-1, RUNS)
        draws.update({f"{n}[{run}]": values[:, i] for i, run in enumerate(_run_labels())})
    stats = tree["sample_stats"] if "sample_stats" in tree.children else {}
    divergences = int(np.asarray(stats["diverging"]).sum()) if "diverging" in stats else 0
    return draws, divergences, timing.get("sample_s")


def simulate_pooled_once(task) -> dict:
    """One simulation of a pooled scene (``task.pooled``); the record
    :func:`.calibration.simulate_once` gives. Never raises."""
    quiet_pymc()
    start = time.perf_counter()
    design_name, pool = POOLED_SBC_SCENES[task.pooled]
    design = read_design(DATA_DIR / "designs" / f"{design_name}.csv")
    held = held_parameters([load_dataset(DATA_DIR / f"{design_name}.csv")])
    record = {"index": task.index, "rejected": {"prior": {}, "data": {}}}
    with tempfile.TemporaryDirectory(prefix="janssen-sbc-pooled-") as folder:
        truth, datasets, record["attempts"] = _draw_data(task, held, pool, design,
                                                         record["rejected"], folder)
        if truth is None:
            record["error"] = f"no usable dataset in {POOLED_MAX_ATTEMPTS} prior draws"
            record["timing"] = {"wall_s": time.perf_counter() - start}
            return record
        try:
            draws, divergences, sample_s = _fit(datasets, pool, task)
        except Exception as err:  # a failed fit is recorded, it must not stop the run
            record["error"] = f"fit failed: {type(err).__name__}: {err}".splitlines()[0]
            record["timing"] = {"wall_s": time.perf_counter() - start}
            return record
    names = pooled_names(task.pooled, held)
    record.update(rank_record(draws, truth, names, thin=POOLED_THIN, rank_draws=task.rank_draws))
    record["thin"], record["divergences"] = POOLED_THIN, divergences
    record["timing"] = {"wall_s": time.perf_counter() - start, "sample_s": sample_s}
    return record
