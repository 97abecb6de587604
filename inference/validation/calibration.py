"""Simulation-based calibration (``janssen sbc``): does the inference return honest intervals?

Talts et al.'s check (2018): draw parameters θ̃ from the prior, simulate a
dataset ỹ from the model's own likelihood with the design of a bundled file,
fit ỹ, and record the rank of θ̃ among L posterior draws. If the model is
fitted correctly, every parameter's rank is uniform on {0, …, L}; a
∪-shaped rank histogram means intervals too narrow, ∩ too wide, a slope a
bias. Per parameter (each held parameter and the products p = K·µ the
model reports) this module gives

- a uniformity p-value, ArviZ's ECDF-based ``pot_c`` test (Tesso et al.
  2026) on the randomised fractional ranks u = (rank + U)/(L + 1), U ~ U(0, 1)
  (exactly uniform under the null, so the test for continuous PIT values
  applies), and a χ² test on ten equal bins of u as a second opinion;
- the coverage of the central 50 % and 94 % posterior intervals;
- the ECDF-difference figure with 95 % simultaneous bands (Säilynoja,
  Bürkner & Vehtari 2022, computed by ``arviz_stats.ecdf_utils.ecdf_pit``).

The simulation. The design (controlled variables) of each bundled file
``data/designs/NAME.csv`` goes through :func:`~.simulation.simulate` without
noise; the noise is then the model's own (:mod:`janssen.models.scenes`):
log-normal with the prior-drawn ``sigma_*`` on forces (``force_N``),
absolute normal on µ and on the tripod angle [deg]. (``simulate``'s
``noise_rel`` is relative on µ and on the angle, which is not the model's
likelihood.) Stick-slip scenes, column and slider, scatter the strength before
the root is solved, which is ``simulate``'s ``noise_rel`` with the prior-drawn
``sigma_*`` (a row may then stick or slide on either side of the transition).
The simulated table is written as the CSV a user
would bring and read back by :func:`~.loading.load_dataset`.

Draws that give no usable data. Two kinds of draw are rejected and redrawn
(each counted in the output, by reason):

- *prior draws outside the physics*: ``simulate`` refuses parameters that
  make a friction coefficient non-positive at a design point (a slider law
  with b·log10(V) < −µ_ref at 100 µm/s, say). This is a condition on θ:
  the simulated θ then come from the prior truncated to the physical
  region, while the fit uses the untruncated prior, so the ranks are exactly
  uniform only as far as the data rule that region out (they do when the
  data are informative; the rejected fraction bounds the effect).
- *simulated data a user's file could not hold*: the loader rejects the
  table (a noisy F_max at or below F_min, µ outside (0, 2), every tilt below
  π/2 as if in radians, a column that never slips), or its model holds other
  parameters than the bundled file's (stick-slip data with fewer than two
  stick-slip velocities hold no βs). This is a condition on ỹ alone, which
  leaves p(θ | ỹ) unchanged: SBC on the accepted data stays exact.

After :data:`MAX_ATTEMPTS` rejected draws, or a fit that raises, the
simulation is recorded as failed and left out of the tests.

Why not ``simuk`` (the ArviZ project's SBC package, 0.3). Its prior SBC
draws θ̃ and ỹ with ``pm.sample_prior_predictive`` and refits with
``pm.observe`` + ``pm.sample`` on the one model it is given. Here that
fails on three counts: (1) the model samples the products z = K·µ as
``Flat``/``HalfFlat`` variables whose prior is a ``Potential``;
``sample_prior_predictive`` cannot draw them and ignores Potentials, so its
θ̃ would not come from the prior; (2) the model is built from the data
(which stick-slip rows stick, which parameters are held, data-driven start
values), so it must be rebuilt for every ỹ, not re-observed; (3) it fits
only with ``pm.sample``, not with this project's engines (Laplace, ADVI,
grid, warm-started NUTS), and runs serially. What it does beyond the loop,
the rank statistic and the ECDF test and bands, comes from ArviZ here too.

Parallel runs. Simulation ``i`` of a scene depends only on ``(seed, i)``:
its prior draws, noise and fit seed come from
``numpy.random.SeedSequence([seed, crc32(designs)], spawn_key=(i, k))``.
So the results are identical serially, on a local process pool
(``--workers N``, spawned processes: a script calling :func:`run_sbc` with
workers needs the usual ``if __name__ == "__main__":`` guard) and on a Dask
cluster (``--scheduler ADDRESS``, the optional extra ``janssen[dask]``); the
first n simulations of a longer run are those of a run with ``--sims n``;
two scenes never share noise, two engines on one scene see the same data.

References: Talts, Betancourt, Simpson, Vehtari & Gelman, "Validating
Bayesian inference algorithms with simulation-based calibration",
arXiv:1804.06788; Säilynoja, Bürkner & Vehtari, "Graphical test for
discrete uniformity and its applications in goodness-of-fit evaluation and
multiple sample comparison", Statistics and Computing 32 (2022); Tesso et
al., "LOO-PIT predictive model checking", arXiv:2603.02928.
"""

import collections
import functools
import json
import math
import multiprocessing
import os
import re
import sys
import tempfile
import threading
import time
import warnings
import zlib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from janssen.data import DATA_DIR
from janssen.models.constants import PAPER
from janssen.models.priors import pop_sd_prior, prior_for
from janssen.models.scenes import PRODUCTS, build_model, held_parameters
from pymc.pytensorf import compile as pm_compile
from pymc.pytensorf import reseed_rngs
from pytensor.compile.mode import Mode
from pytensor.tensor.random.type import RandomGeneratorType

from .. import compile_cache
from ..convergence import ess_bulk, ess_tail
from ..engines import ENGINES, quiet_pymc, run_engine
from ..errors import InputError, UsageError
from ..loading import load_dataset
from ..output import atomic_directory
from ..reuse import compiled_spec
from ..simulation import PARAMETERS, read_design, simulate
from .pooled_sbc import POOLED_SBC_SCENES, pooled_names, simulate_pooled_once
from .ranks import rank_record

__all__ = ["SBC_SCENES", "RANK_DRAWS", "THIN", "AUTO_THIN", "REFIT_MARGIN", "MAX_ATTEMPTS", "Task",
           "scene_designs", "simulate_once", "auto_workers", "run_sbc", "rank_tests", "sbc_json",
           "sbc_figure", "format_sbc_table"]

#: Scene name → bundled designs (``data/designs/NAME.csv``) simulated together.
#: Any single bundled design name (``column_velocity_rh``...) is accepted as well.
SBC_SCENES = {
    "column": ("column_height_16um",),
    "slider": ("slider_rh40",),
    "stickslip": ("stickslip",),
    # rows on both sides of V_c = 4.39 µm/s, within 1–3 % of it: the steady rows'
    # probability and the near-tangent rows' Jacobian are what it calibrates
    "stickslip_transition": ("stickslip_transition",),
    "tripod": ("tripod",),
    "static_janssen": ("static_janssen",),
    "static": ("tripod", "static_janssen"),
    "slider_stickslip": ("slider_stickslip",),
    # four slider runs of slider_dry's design, mu_ref_slider pooled (.pooled_sbc)
    "slider_pooled": (POOLED_SBC_SCENES["slider_pooled"][0],),
    "wall_stress": ("wall_stress",),
}
#: Posterior draws the truth is ranked among (L): ranks take L + 1 = 100 values.
RANK_DRAWS = 99
#: Draws per rank draw: the fit draws L·thin and every thin-th is ranked (NUTS
#: draws are autocorrelated); the coverage intervals use all of them. ``"auto"``
#: (the default) thins by the chain's own autocorrelation: :data:`AUTO_THIN`.
THIN = "auto"
#: ``thin="auto"``: a fit of L·3 draws is kept if its smallest bulk and tail ESS
#: over the reported parameters is at least L (the L rank draws, every third,
#: then hold an ESS of about L: Talts et al.'s "thin to the ESS", §5.1). Else the
#: simulation is fitted again with the thinning the pilot's own ESS per draw asks
#: for (:func:`_refit_thin`), and if that still falls short, with L·10 draws (the
#: fixed thinning of earlier releases, kept whatever its ESS). The first number
#: only sets the cost: on the column (K and µ correlated) the chains' ESS per draw
#: was 0.37–0.87 (16 simulations at L·2, median 0.6), so L·2 failed the rule for
#: 38 % of simulations and L·3 passes most of them in 600 NUTS steps instead of 1300.
AUTO_THIN = (3, 10)
#: Safety factor on the thinning the pilot's ESS per draw predicts: an ESS from
#: L·3 draws is itself uncertain by ~10–20 %.
REFIT_MARGIN = 1.3
#: Rejected prior draws or datasets after which a simulation counts as failed.
MAX_ATTEMPTS = 50
#: Bins of the χ² test on the fractional ranks.
CHI2_BINS = 10

# kind of file → (scene of ``simulate``, observed column, noise kind, noise parameter)
_KIND = {
    "column": ("column", "force_N", "log", "sigma_column"),
    "slider": ("slider", "mu", "rel", "sigma_slider"),
    # the stick-slip scatter is the strength's, drawn by simulate before the root is solved
    "stickslip": ("stickslip", "force_max_N", "strength", "sigma_stickslip"),
    "tripod": ("static", "tilt_deg", "abs", "sigma_tilt"),
    "static_janssen": ("static", "force_N", "log", "sigma_static"),
    "slider_stickslip": ("slider_stickslip", "force_max_N", "strength",
                         "sigma_slider_stickslip"),
    "wall_stress": ("wall_stress", "wall_stress_Pa", "log", "sigma_wall_stress"),
}


@dataclass(frozen=True)
class Task:
    """One simulation: everything a worker process needs (picklable)."""

    designs: tuple
    index: int
    seed: int
    engine: str = "nuts"
    rank_draws: int = RANK_DRAWS
    thin: int | str = THIN
    tune: int | None = None
    priors: tuple = ()
    constants: object = None
    pooled: str | None = None  # a pooled scene (.pooled_sbc)


@dataclass
class _Design:
    name: str
    kind: str
    frame: object  # design cells as text (``read_design``)


# --------------------------------------------------------------------------- designs

def _design_names():
    return sorted(p.stem for p in (DATA_DIR / "designs").glob("*.csv"))


def scene_designs(scene: str) -> tuple:
    """Bundled design names of ``scene`` (a key of :data:`SBC_SCENES` or a design name).

    Raises
    ------
    UsageError
        For an unknown scene; the message lists the valid names.
    """
    if scene in SBC_SCENES:
        return SBC_SCENES[scene]
    if scene in _design_names():
        return (scene,)
    raise UsageError(f"unknown scene {scene!r} for sbc; use one of {', '.join(SBC_SCENES)} "
                     f"or a bundled design: {', '.join(_design_names())}")


@functools.lru_cache(maxsize=None)
def _bundled(names: tuple):
    """Designs and the datasets of the bundled files (for the held parameters)."""
    datasets = [load_dataset(DATA_DIR / f"{n}.csv") for n in names]
    designs = [_Design(n, ds.kind, read_design(DATA_DIR / "designs" / f"{n}.csv"))
               for n, ds in zip(names, datasets, strict=True)]
    return designs, datasets


# --------------------------------------------------------------------------- prior draws

@functools.lru_cache(maxsize=16)
def _prior_sampler(items: tuple, thread: int):
    """A compiled function drawing every ``(name, Prior)`` of ``items`` once.

    Compiled once per process and thread (PyMC's ``pm.draw`` compiles on
    every call, ~0.4 s); its random generators are reseeded for each
    simulation, so threads of one Dask worker must not share it. Linked by
    PyTensor's Python linker, not Numba: the draws are the same bit for bit
    (the truncated normals are SciPy's either way; checked on the priors of
    all six scenes of :data:`SBC_SCENES`, 50 draws each), and Numba's first call
    cost 0.8–2.4 s of JIT per process, the cost of ~5 column simulations.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fn = pm_compile([], [prior.pymc_dist() for _, prior in items], random_seed=0,
                        mode=Mode(linker="py", optimizer="fast_run"))
    rngs = [v for v in fn.get_shared() if isinstance(v.type, RandomGeneratorType)]
    return fn, rngs


def _prior_draws(names, priors, seed_sequence):
    """Generator of prior draws ``{name: value}`` of ``names``, reproducible from the seed."""
    items = tuple((n, prior_for(n, priors)) for n in names)
    fn, rngs = _prior_sampler(items, threading.get_ident())
    reseed_rngs(rngs, [int(x) for x in seed_sequence.generate_state(4)])
    while True:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            values = fn()
        yield {n: float(v) for (n, _), v in zip(items, values, strict=True)}


def _ranked(names) -> list:
    """The reported names that are ranked: all but a slider file's predicted F_max at its
    median F_min (``force_max_N_pred_<file>``, a function of µs0 and βs, which are)."""
    return [n for n in names if not n.startswith("force_max_N_pred_")]


def _with_products(truth: dict) -> dict:
    """Add the products ``p = K·µ``... that the model reports."""
    out = dict(truth)
    if "K" in truth:
        out.update({product: truth["K"] * truth[name] for name, product in PRODUCTS.items()
                    if name in truth})
    return out


# --------------------------------------------------------------------------- simulation

def _reason(err: InputError) -> str:
    """A rejection reason without the numbers (so that reasons can be counted)."""
    rule = re.sub(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", err.rule, flags=re.I)
    return f"{err.column}: {rule}" if err.column else rule


def _simulate_table(design: _Design, truth: dict, rng, constants):
    """The file an experiment of ``design`` would give at ``truth``, with the model's noise."""
    params = {n: truth.get(n, 0.0) for n in PARAMETERS}
    if design.kind == "stickslip":  # its humidity slope of µs0 is c_rh_s; c_rh is refused
        del params["c_rh"]
    scene, column, kind, sigma_name = _KIND[design.kind]
    # seed: the F_min level's noise (sigma_f_min, drawn inside simulate) and the
    # stick-slip strength scatter must differ from one simulation to the next
    table = simulate(scene, design.frame, params=params,
                     noise_rel=truth[sigma_name] if kind == "strength" else 0.0,
                     seed=int(rng.integers(2**31)), constants=constants)
    if kind == "strength":
        return table
    z = rng.standard_normal(len(table))
    sigma = truth[sigma_name]
    exact = table[column].to_numpy(dtype=float)
    table[column] = (exact * np.exp(sigma * z) if kind == "log"
                     else exact * (1.0 + sigma * z) if kind == "rel" else exact + sigma * z)
    return table


def _load_tables(tables, folder):
    """Write the tables as CSV files and read them back as a user's files would be."""
    datasets = []
    for name, table in tables:
        path = Path(folder) / f"{name}.csv"
        table.to_csv(path, index=False, na_rep="", lineterminator="\n")
        datasets.append(load_dataset(path))
    return datasets


def _draw_data(designs, held, priors, constants, seeds, rejected):
    """Prior draws and simulated datasets until one is usable; count the rejections."""
    draws = _prior_draws(held, priors, seeds[0])
    rng = np.random.default_rng(seeds[1])
    with tempfile.TemporaryDirectory(prefix="janssen-sbc-") as folder:
        for attempt in range(1, MAX_ATTEMPTS + 1):
            truth = next(draws)
            try:
                tables = [(d.name, _simulate_table(d, truth, rng, constants)) for d in designs]
            except InputError as err:  # a condition on θ: outside the physics
                key = _reason(err)
                rejected["prior"][key] = rejected["prior"].get(key, 0) + 1
                continue
            try:
                datasets = _load_tables(tables, folder)
            except InputError as err:  # a condition on the data alone
                key = _reason(err)
                rejected["data"][key] = rejected["data"].get(key, 0) + 1
                continue
            now_held = held_parameters(datasets)
            if now_held != held:
                lost = sorted(set(held) - set(now_held))
                key = f"the model of the data holds no {', '.join(lost)}" if lost else \
                    f"the model of the data holds {', '.join(now_held)}"
                rejected["data"][key] = rejected["data"].get(key, 0) + 1
                continue
            return truth, datasets, attempt
    return None, None, MAX_ATTEMPTS


def _seeds(seed: int, index: int, designs: tuple):
    """Independent seed sequences of simulation ``index``: prior, noise, fit.

    The designs enter the entropy so that two scenes run with the same seed
    do not share their noise (their SBCs are then independent experiments);
    the engine does not, so engines compared on one scene see the same data.
    """
    entropy = [seed, zlib.crc32(",".join(designs).encode())]
    return [np.random.SeedSequence(entropy, spawn_key=(index, k)) for k in range(3)]


def _rank_ess(draws, names) -> float:
    """The smallest bulk and tail ESS over ``names`` of one chain's draws."""
    return min(min(ess_bulk(draws[n]), ess_tail(draws[n])) for n in names)


def _fit_thinned(datasets, task, fit_seed):
    """The fit of a simulation under ``task.thin`` (:data:`AUTO_THIN` if "auto"):
    ``(names, draws, stats, thin)``; ``stats["rank_ess"]``, the ESS that chose it."""
    thin = AUTO_THIN[0] if task.thin == "auto" else int(task.thin)
    while True:
        names, draws, stats = _fit_draws(datasets, task, fit_seed, thin)
        stats["rank_ess"] = _rank_ess(draws, names)
        if task.thin != "auto" or thin == AUTO_THIN[-1] or stats["rank_ess"] >= task.rank_draws:
            return names, draws, stats, thin  # (NaN, a stuck chain, is not enough)
        thin = _refit_thin(thin, stats["rank_ess"], task.rank_draws)


def _refit_thin(thin, ess, rank_draws) -> int:
    """The next thinning after a fit at ``thin`` whose smallest ESS ``ess`` fell short of
    ``rank_draws`` (L): the one at which its ESS per draw would reach L, times
    :data:`REFIT_MARGIN`, at least one more than ``thin``, at most ``AUTO_THIN[-1]``
    (also when ``ess`` is NaN or zero: a stuck chain predicts nothing)."""
    last = AUTO_THIN[-1]
    if not ess > 0:
        return last
    wanted = math.ceil(REFIT_MARGIN * thin * rank_draws / ess)
    return int(min(last, max(thin + 1, wanted)))


def _fit_draws(datasets, task, fit_seed, thin):
    """Posterior draws ``{name: 1-d array}`` of the reported parameters, and fit stats."""
    spec = build_model(datasets, priors=dict(task.priors), constants=task.constants or PAPER,
                       observed_as_data=True)
    # Every simulation of a scene has the bundled design: one compiled model per process,
    # the simulated observations swapped in by pm.set_data (the same posterior as a fresh
    # build, .reuse).
    spec, fn = compiled_spec(spec)
    tree, timing = run_engine(spec.model, engine=task.engine, draws=task.rank_draws * thin,
                              tune=task.tune, chains=1, seed=fit_seed,
                              initvals=spec.chain_initvals(1, fit_seed), fn=fn)
    post = tree["posterior"]
    draws = {n: np.asarray(post[n]).ravel() for n in spec.parameters}
    stats = {"sample_s": timing.get("sample_s")}
    if "sample_stats" in tree.children and "diverging" in tree["sample_stats"]:
        stats["divergences"] = int(np.asarray(tree["sample_stats"]["diverging"]).sum())
    return spec.parameters, draws, stats


def simulate_once(task: Task) -> dict:
    """Run simulation ``task.index``: draw, simulate, fit, rank. Never raises.

    Returns
    -------
    dict
        ``index``; ``rejected`` ({"prior": {reason: n}, "data": {reason: n}});
        on success ``truth``, ``rank`` (0…L), ``in_50`` / ``in_94`` (truth
        inside the central interval), ``mean``, ``sd`` per parameter,
        ``divergences`` (NUTS), ``thin`` (the thinning used) and ``rank_ess``
        (the fit's smallest bulk/tail ESS); on failure ``error``. ``timing`` holds the
        wall times (the only entries that differ between identical runs).
    """
    quiet_pymc()
    start = time.perf_counter()
    designs, bundled = _bundled(task.designs)
    held = held_parameters(bundled)
    prior_seed, noise_seed, fit_seed = _seeds(task.seed, task.index, task.designs)
    record = {"index": task.index, "rejected": {"prior": {}, "data": {}}}
    truth, datasets, attempts = _draw_data(designs, held, dict(task.priors),
                                           task.constants or PAPER,
                                           (prior_seed, noise_seed), record["rejected"])
    record["attempts"] = attempts
    if truth is None:
        record["error"] = f"no usable dataset in {MAX_ATTEMPTS} prior draws"
        record["timing"] = {"wall_s": time.perf_counter() - start}
        return record
    try:
        names, draws, stats, thin = _fit_thinned(datasets, task,
                                                 int(fit_seed.generate_state(1)[0]))
    except Exception as err:  # a failed fit is recorded, it must not stop the run
        record["error"] = f"fit failed: {type(err).__name__}: {err}".splitlines()[0]
        record["timing"] = {"wall_s": time.perf_counter() - start}
        return record
    truth = _with_products(truth)
    names = _ranked(names)
    record.update(rank_record(draws, truth, names, thin=thin, rank_draws=task.rank_draws))
    record["thin"], record["rank_ess"] = thin, stats["rank_ess"]
    if "divergences" in stats:
        record["divergences"] = stats["divergences"]
    record["timing"] = {"wall_s": time.perf_counter() - start, "sample_s": stats["sample_s"]}
    return record


# --------------------------------------------------------------------------- running

#: Times a simulation is run again, alone, after a worker process died while it ran
#: (killed by the OOM killer or a signal, a crash in compiled code); a simulation
#: whose worker dies that many times more is recorded as failed.
POOL_RESTARTS = 2


def _worker_died(task, deaths):
    return {"index": task.index, "rejected": {"prior": {}, "data": {}},
            "error": f"its worker process died {deaths} times"}


def _stop_pool(pool):
    """Cancel what has not started and end the workers now (Ctrl-C, SIGTERM)."""
    pool.shutdown(wait=False, cancel_futures=True)
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        if proc.is_alive():  # a simulation runs for seconds to minutes: do not wait
            proc.terminate()
    for proc in procs:  # reap them (a fraction of a second), so that nothing a dying
        proc.join(timeout=2.0)  # worker prints lands after the interrupted line


#: Simulations per worker below which a process pool does not pay: a spawned worker
#: costs ~3 s to start (imports, the compile from the graph cache), about ten column
#: simulations (measured, docs/speed.md).
SIMS_PER_WORKER = 10


def auto_workers(sims: int) -> int:
    """Local worker processes for ``sims`` simulations: one per CPU, no more than one
    per :data:`SIMS_PER_WORKER` simulations (1: in this process)."""
    return max(1, min(os.cpu_count() or 1, sims // SIMS_PER_WORKER))


def _worker_start(graphs):
    """A pool worker compiles through the parent's graph cache (if it has one on)."""
    if graphs is not None:
        compile_cache.enable(graphs)


def _map_local(tasks, workers, progress, *, simulate=simulate_once, restarts=POOL_RESTARTS):
    """Yield one record per task, serially or on a process pool of ``workers``.

    A worker that dies breaks the whole pool and every simulation running in
    it. The pool is restarted; the simulations that were running are run again
    one at a time (the seeds make each the same simulation), so the one that
    kills its worker is found and, after ``restarts`` more deaths, recorded as
    failed; the others go on in parallel and the run completes. Each death is
    reported on stderr.
    """
    if workers == 1:
        for task in tasks:
            yield simulate(task)
            progress()
        return
    fresh, suspects = collections.deque(tasks), collections.deque()
    deaths = collections.Counter()
    while fresh or suspects:
        # spawn: a fresh interpreter per worker, no forked PyTensor/BLAS state
        pool = ProcessPoolExecutor(max_workers=workers,
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_start,
                                   initargs=(compile_cache.current_directory(),))
        running, lost = {}, []
        try:
            while (fresh or suspects or running) and not lost:
                if suspects:  # alone, so that a death names its simulation
                    if not running:
                        task = suspects.popleft()
                        running[pool.submit(simulate, task)] = task
                else:  # at most one per worker in flight: a death loses only those
                    while fresh and len(running) < workers:
                        task = fresh.popleft()
                        running[pool.submit(simulate, task)] = task
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                    wait(running)  # every future of a broken pool fails at once
                    done = list(running)
                for fut in done:
                    task = running.pop(fut)
                    if isinstance(fut.exception(), BrokenProcessPool):
                        lost.append(task)
                        continue
                    yield fut.result()
                    progress()
        except BaseException:
            _stop_pool(pool)
            raise
        if not lost:
            # Every result is in: the workers end while the parent ranks (joining
            # them took 1.35 s, the tail of a 19 s column SBC).
            pool.shutdown(wait=False)
            continue
        pool.shutdown(wait=True)
        names = ", ".join(str(t.index) for t in lost)
        print(f"janssen sbc: a worker process died running simulation(s) {names}",
              file=sys.stderr, flush=True)
        for task in lost:
            deaths[task.index] += 1
            if deaths[task.index] > restarts:
                print(f"janssen sbc: simulation {task.index} killed its worker "
                      f"{deaths[task.index]} times: recorded as failed",
                      file=sys.stderr, flush=True)
                yield _worker_died(task, deaths[task.index])
                progress()
            else:
                suspects.append(task)


def _map_dask(tasks, scheduler, progress):
    try:
        # dask.distributed: an optional extra (janssen[dask]), absent from a plain install
        from distributed import Client, as_completed
    except ImportError:
        raise UsageError("--scheduler needs the optional package dask.distributed "
                         "(pip install 'janssen[dask]')") from None
    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, timeout="20s") if own else scheduler
    except (OSError, TimeoutError, ValueError) as err:
        raise UsageError(f"--scheduler {scheduler}: cannot connect "
                         f"({str(err).splitlines()[0] if str(err) else type(err).__name__})"
                         ) from None
    try:
        futures = client.map(simulate_once, tasks, pure=False)
        for fut in as_completed(futures):
            yield fut.result()
            progress()
    finally:
        if own:
            client.close()


def _merge_rejections(records):
    out = {"prior": {}, "data": {}}
    for r in records:
        for kind in out:
            for reason, n in r["rejected"][kind].items():
                out[kind][reason] = out[kind].get(reason, 0) + n
    return out


def run_sbc(scene, *, sims=100, engine="nuts", rank_draws=RANK_DRAWS, thin=THIN, tune=None,
            seed=0, workers=None, scheduler=None, priors=None, constants=None,
            progress=None) -> dict:
    """Simulation-based calibration of ``scene`` with ``sims`` simulations.

    Parameters
    ----------
    scene : str
        A key of :data:`SBC_SCENES` or a bundled design name.
    sims : int
        Number of simulations.
    engine : str
        Inference engine (:mod:`.engines`), one chain per fit.
    rank_draws : int
        L, the draws the truth is ranked among.
    thin : int or "auto"
        Each fit draws ``rank_draws · thin`` and ranks every ``thin``-th;
        "auto": by the chain's ESS (:data:`AUTO_THIN`).
    tune : int, optional
        NUTS tuning steps (the engine's default if None).
    seed : int
        Seed of everything; simulation ``i`` depends on ``(seed, i)`` only.
    workers : int, optional
        Local processes (1: in this process); None: :func:`auto_workers`.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (or client) to run the simulations on.
    priors : dict, optional
        ``{name: Prior}`` overrides, used both to draw and to fit.
    constants : Constants, optional
        Geometry and material constants (the paper's by default).
    progress : callable, optional
        Called as ``progress(done, total)`` after each simulation.

    Returns
    -------
    dict
        ``scene``, ``designs``, ``sims``, ``completed``, ``engine``,
        ``rank_draws``, ``thin``, ``seed``, ``parameters`` (per parameter:
        ``p_value``, ``p_value_chi2``, ``coverage`` (94 %), ``coverage_50``,
        ``coverage_94``), ``rejected``, ``failed``, ``records`` (one per
        simulation, by index) and ``timing``.
    """
    if sims < 1:
        raise UsageError("--sims must be at least 1")
    if workers is None:
        workers = 1 if scheduler is not None else auto_workers(sims)
    if workers < 1:
        raise UsageError("--workers must be at least 1")
    if scheduler is not None and workers != 1:
        raise UsageError("give --workers N or --scheduler ADDRESS, not both")
    if engine not in ENGINES:
        raise UsageError(f"unknown engine {engine!r}; use one of {', '.join(ENGINES)}")
    if rank_draws < 1 or not (thin == "auto" or isinstance(thin, int) and thin >= 1):
        raise UsageError(f"rank_draws must be at least 1 and thin 'auto' or at least 1, got "
                         f"{rank_draws} and {thin!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {seed}")
    names = scene_designs(scene)
    _, bundled = _bundled(names)
    pooled = POOLED_SBC_SCENES.get(scene)
    if pooled and scheduler is not None:
        raise UsageError(f"sbc {scene}: a pooled scene runs on local workers, not --scheduler")
    bundled_spec = build_model(bundled, priors=dict(priors or {}), constants=constants or PAPER)
    reported = (pooled_names(scene, held_parameters(bundled)) if pooled
                else _ranked(bundled_spec.parameters))
    if pooled:  # the population spreads' priors, drawn from and fitted with
        bundled_spec.priors.update({f"{n}_pop_sd": pop_sd_prior(n)[0] for n in pooled[1]})
    # Truths are drawn from the priors the fits use: the model's own rules (with a static
    # Janssen file K is counted once, under the weak prior) and the user's overrides.
    # Drawn from the default narrow K prior and fitted under the weak one, static_janssen
    # failed SBC: K p = 0.0004, µ_s p = 0.006, 94 % intervals covering 100 of 100.
    priors = {**bundled_spec.priors, **dict(priors or {})}
    tasks = [Task(designs=names, index=i, seed=int(seed), engine=engine, rank_draws=rank_draws,
                  thin=thin, tune=tune, priors=tuple(sorted(priors.items())),
                  constants=constants, pooled=scene if pooled else None) for i in range(sims)]
    start, done = time.perf_counter(), [0]

    def tick():
        done[0] += 1
        if progress is not None:
            progress(done[0], sims)

    if scheduler is not None or workers > 1:  # this process mostly waits: import now
        threading.Thread(target=_import_rank_tests, daemon=True).start()
    results = (_map_dask(tasks, scheduler, tick) if scheduler is not None
               else _map_local(tasks, workers, tick, simulate=simulate_pooled_once) if pooled
               else _map_local(tasks, workers, tick))
    records = sorted(results, key=lambda r: r["index"])
    ok = [r for r in records if "error" not in r]
    result = {
        "scene": scene, "designs": list(names), "sims": sims, "completed": len(ok),
        "engine": engine, "rank_draws": rank_draws, "thin": thin,
        "thin_used": {str(t): sum(r["thin"] == t for r in ok)
                      for t in sorted({r["thin"] for r in ok})},
        "seed": int(seed),
        "parameters": rank_tests(ok, reported, rank_draws=rank_draws, seed=int(seed)),
        "rejected": _merge_rejections(records),
        "failed": {r["index"]: r["error"] for r in records if "error" in r},
        "records": records,
        "timing": {"wall_s": time.perf_counter() - start,
                   "fit_s_mean": (float(np.mean([r["timing"]["wall_s"] for r in ok]))
                                  if ok else None),
                   "workers": workers if scheduler is None else None,
                   "scheduler": None if scheduler is None else str(scheduler)},
    }
    return result


# --------------------------------------------------------------------------- statistics

def fractional_ranks(ranks, *, rank_draws, seed):
    """Randomised fractional ranks ``u = (rank + U)/(L + 1)``, exactly U(0, 1) under the null.

    ``ranks`` is (simulations, parameters); ``U`` comes from ``seed``, one
    per entry in simulation order.
    """
    ranks = np.asarray(ranks, float)
    jitter = np.random.default_rng([seed, 0x5BC]).uniform(size=ranks.shape)
    return (ranks + jitter) / (rank_draws + 1)


def _import_rank_tests():
    """Import what :func:`rank_tests` needs (arviz_stats, which imports scipy.stats: ~1.9 s),
    in a thread while the workers simulate, not after them."""
    # local: the rank tests' libraries, in the parent only (see rank_tests)
    from arviz_stats.base import array_stats  # noqa: F401
    from scipy.stats import chisquare  # noqa: F401


def rank_tests(records, names, *, rank_draws, seed) -> dict:
    """Uniformity p-values and interval coverage per parameter.

    Returns
    -------
    dict
        ``{name: {"p_value", "p_value_chi2", "coverage", "coverage_50",
        "coverage_94", "mean_rank"}}`` (``None`` where no simulation
        completed); ``coverage`` is the 94 % one.
    """
    # arviz_stats (+2.9 s over NumPy) and scipy.stats (+1.1 s) in the parent only, at the
    # end: each spawned SBC worker imports this module and needs neither
    from arviz_stats.base import array_stats
    from scipy.stats import chisquare

    out = {}
    if not records:
        return {n: dict.fromkeys(("p_value", "p_value_chi2", "coverage", "coverage_50",
                                  "coverage_94", "mean_rank")) for n in names}
    ranks = np.array([[r["rank"][n] for n in names] for r in records])
    u = fractional_ranks(ranks, rank_draws=rank_draws, seed=seed)
    p_ecdf = np.atleast_1d(array_stats.uniformity_test(u.T, axis=-1, method="pot_c")[0])
    for j, n in enumerate(names):
        counts = np.bincount(np.minimum((u[:, j] * CHI2_BINS).astype(int), CHI2_BINS - 1),
                             minlength=CHI2_BINS)
        cov = {lvl: float(np.mean([r[f"in_{lvl}"][n] for r in records])) for lvl in (50, 94)}
        out[n] = {"p_value": float(p_ecdf[j]),
                  "p_value_chi2": float(chisquare(counts).pvalue),
                  "coverage": cov[94], "coverage_50": cov[50], "coverage_94": cov[94],
                  "mean_rank": float(ranks[:, j].mean() / rank_draws)}
    return out


def sbc_json(result: dict) -> dict:
    """The JSON object of DESIGN.md §6 (plus counts), without the per-simulation records."""
    return {k: v for k, v in result.items() if k != "records"} | {
        "timing": {k: (round(v, 3) if isinstance(v, float) else v)
                   for k, v in result["timing"].items()}}


# --------------------------------------------------------------------------- outputs

def sbc_figure(result: dict, path, *, band_prob=0.95):
    """ECDF of the fractional ranks minus the uniform CDF, with simultaneous bands.

    One panel per parameter; the grey band holds the whole ECDF difference
    with probability ``band_prob`` under uniform ranks (Säilynoja et al.
    2022, ``arviz_stats.ecdf_utils.ecdf_pit``).
    """
    # matplotlib (Agg chosen before pyplot) and arviz_stats for the figure only: each
    # spawned SBC worker imports this module (pyplot +0.5 s, arviz_stats +2.9 s)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # as above
    from arviz_stats.ecdf_utils import ecdf_pit  # as above

    names = list(result["parameters"])
    ok = [r for r in result["records"] if "error" not in r]
    ranks = np.array([[r["rank"][n] for n in names] for r in ok])
    u = fractional_ranks(ranks, rank_draws=result["rank_draws"], seed=result["seed"])
    ncols = min(len(names), 3)
    nrows = math.ceil(len(names) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 2.9 * nrows), squeeze=False,
                             sharex=True, sharey=True, layout="constrained")
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for j, (ax, name) in enumerate(zip(axes.flat, names, strict=False)):
        x, ecdf, lo, hi = ecdf_pit(u[:, j], band_prob, 1000,
                                   rng=np.random.default_rng([result["seed"], j]))
        ax.fill_between(x, lo - x, hi - x, step="post", color="0.8", lw=0,
                        label=f"{100 * band_prob:g} % simultaneous band")
        ax.step(x, ecdf - x, where="post", color="C0", lw=1.3, label="ECDF − uniform")
        ax.axhline(0, color="0.4", lw=0.7, ls=":")
        s = result["parameters"][name]
        ax.set_title(f"{name}: p = {s['p_value']:.2f}, 94 % coverage {s['coverage']:.2f}",
                     fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("fractional rank of the truth [-]")
    for ax in axes[:, 0]:
        ax.set_ylabel("ECDF difference [-]")
    axes.flat[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"SBC of {result['scene']}: {len(ok)} simulations, engine {result['engine']}, "
                 f"L = {result['rank_draws']}", fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _records_table(result):
    rows = []
    for r in result["records"]:
        row = {"index": r["index"], "attempts": r.get("attempts"), "error": r.get("error", "")}
        for key in ("truth", "rank", "in_50", "in_94", "mean", "sd"):
            row.update({f"{key}_{n}": v for n, v in r.get(key, {}).items()})
        rows.append(row)
    return pd.DataFrame(rows)


def write_sbc_outputs(result: dict, out_dir) -> list:
    """``sbc.json``, ``simulations.csv`` (one row per simulation) and ``sbc_ecdf.png``."""
    with atomic_directory(out_dir) as tmp:
        (tmp / "sbc.json").write_text(json.dumps(sbc_json(result), indent=2) + "\n")
        _records_table(result).to_csv(tmp / "simulations.csv", index=False)
        if result["completed"]:
            sbc_figure(result, tmp / "sbc_ecdf.png")
    return [Path(out_dir) / n for n in ("sbc.json", "simulations.csv", "sbc_ecdf.png")]


def format_sbc_table(result: dict) -> str:
    """The terminal report: a line of counts, a table, and a sentence."""
    rej = result["rejected"]
    n_prior, n_data = sum(rej["prior"].values()), sum(rej["data"].values())
    head = (f"janssen sbc: {result['scene']} ({', '.join(result['designs'])}), "
            f"{result['completed']}/{result['sims']} simulations, engine {result['engine']}, "
            f"L = {result['rank_draws']}, thin {_thin_text(result)}, seed {result['seed']}, "
            f"{result['timing']['wall_s']:.0f} s")
    lines = [head, f"redrawn: {n_prior} prior draws outside the physics, {n_data} simulated "
                   f"datasets unusable; {len(result['failed'])} simulations failed"]
    for kind in ("prior", "data"):
        for reason, n in sorted(rej[kind].items(), key=lambda kv: -kv[1]):
            lines.append(f"  {n:>4} × {kind}: {reason}")
    cols = f"{'parameter':<16}{'p (ECDF)':>10}{'p (chi2)':>10}{'cover 50%':>11}{'cover 94%':>11}"
    lines += [cols, "-" * len(cols)]
    params = result["parameters"]
    for name, s in params.items():
        if s["p_value"] is None:
            lines.append(f"{name:<16}{'—':>10}")
            continue
        lines.append(f"{name:<16}{s['p_value']:>10.3f}{s['p_value_chi2']:>10.3f}"
                     f"{s['coverage_50']:>11.2f}{s['coverage_94']:>11.2f}")
    lines.append(_verdict(result))
    return "\n".join(lines)


def _thin_text(result) -> str:
    used = result.get("thin_used") or {}
    if result["thin"] != "auto" or not used:
        return str(result["thin"])
    return "auto (" + ", ".join(f"{t} in {n}" for t, n in used.items()) + ")"


def _verdict(result) -> str:
    params = {n: s for n, s in result["parameters"].items() if s["p_value"] is not None}
    if not params:
        return "No simulation completed: nothing to test."
    alpha = 0.05 / len(params)  # Bonferroni over the parameters
    bad = [f"{n} (p = {s['p_value']:.3g})" for n, s in params.items() if s["p_value"] < alpha]
    n = result["completed"]
    half = 1.96 * math.sqrt(0.94 * 0.06 / n)
    if bad:
        return (f"Ranks NOT uniform for {', '.join(bad)} at the 5 % level over "
                f"{len(params)} parameters: the inference is miscalibrated there.")
    return (f"Ranks consistent with uniform for every parameter (smallest p = "
            f"{min(s['p_value'] for s in params.values()):.3g}); with {n} simulations a "
            f"calibrated 94 % interval covers {0.94 - half:.2f}–{min(0.94 + half, 1):.2f}.")
