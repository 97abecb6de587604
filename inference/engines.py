"""Inference engines: each returns an ``xarray.DataTree`` with the same groups.

Every engine gives ``posterior`` (chain, draw) holding the free variables in
their constrained space and the model's deterministics, plus
``observed_data``; the MCMC engines add ``sample_stats``. The fitting layer
then adds ``log_likelihood`` and ``posterior_predictive`` the same way for
all, so that summaries, figures and comparisons do not care which engine ran
(DESIGN.md §5).

=========  ===============================================================
``nuts``   NUTS (:mod:`.sampler`: Stan's algorithm, on PyMC's model and its
           compiled ``logp, ∇logp``), warm-started from the Laplace
           approximation: the chains start at independent draws from it and
           the (dense) metric starts at its covariance, so a short tuning
           phase suffices (:data:`WARM_TUNE`; dense only where the Laplace
           correlations exceed :data:`DENSE_ABOVE`). The chains run one after
           another in this process: with PyMC's per-step overhead gone a
           worker process's ~3 s start-up costs more than any chain here.
``nutpie`` nutpie's Rust NUTS on the Numba-compiled model (optional extra), started
           about the Laplace mode; the compiled model is kept per PyMC model
           and given its current data (``with_data``) at each fit.
``laplace`` Gaussian at the posterior mode in the unconstrained space,
           covariance the inverse Hessian (finite differences of the exact
           gradient); independent draws mapped back to the constrained space.
``advi``   PyMC's mean-field ADVI (``pm.fit(method="advi")``), started at
           the Laplace mode and sds (cold, from the data-driven point, with
           ``warm=False``: PyMC's defaults then need far more than 3·10⁴
           iterations on posteriors this sharp); independent draws.
``grid``   Dense quadrature for models with at most :data:`GRID_MAX_DIM`
           free (unconstrained) dimensions: a grid of ``n`` points per
           dimension on the Laplace mode ± :data:`GRID_HALF_WIDTH` sds along
           the principal axes, weights ∝ exp(logp); draws resample the grid.
           Serves as the reference posterior of the benchmark.
=========  ===============================================================

References: Bishop, *Pattern Recognition and Machine Learning* §4.4 (Laplace
approximation); Kucukelbir et al., "Automatic Differentiation Variational
Inference", JMLR 18 (2017); Hoffman & Gelman, "The No-U-Turn Sampler",
JMLR 15 (2014).
"""

import contextlib
import gc
import logging
import re
import time
import warnings
import weakref
from dataclasses import dataclass

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import xarray as xr
from pymc.initial_point import make_initial_point_fn
from pymc.pytensorf import join_nonshared_inputs
from pytensor.compile.sharedvalue import SharedVariable
from pytensor.graph.replace import vectorize_graph
from scipy.optimize import minimize

from .compile_cache import compile_function
from .engine_names import ENGINES
from .errors import UsageError
from .sampler import STAN_REGULARISER, StepSizeSearchError, nuts_chain
from .unconstrained import (
    logp_dlogp,
    ravel_point,
    raveled_function,
    unravel_point,
    value_layout,
)

__all__ = ["run_engine", "paused_gc", "ENGINES", "EngineUnavailable", "GRID_MAX_DIM",
           "GRID_HALF_WIDTH", "WARM_TUNE", "WARM_START_TUNE", "adaptation_of",
           "check_warm_start", "adaptation_in_layout", "TARGET_ACCEPT", "Laplace",
           "laplace_approximation", "GridQuadrature", "grid_quadrature", "weighted_moments",
           "quiet_pymc", "STUCK_FRACTION", "stuck_fraction", "restarting_chain"]

#: Most free unconstrained dimensions the grid engine accepts (n³ points).
GRID_MAX_DIM = 3
#: Half width of the grid in Laplace standard deviations along each principal axis.
GRID_HALF_WIDTH = 7.0
#: Default points per dimension of the grid engine, by dimension.
GRID_POINTS = {1: 401, 2: 101, 3: 41}
#: NUTS tuning steps when the Laplace warm start worked (``--tune`` overrides).
WARM_TUNE = 300
#: ADVI iterations when not given.
ADVI_ITERATIONS = 10_000
#: Learning rate of ADVI's optimiser (adagrad_window) after the Laplace warm start.
ADVI_WARM_RATE = 1e-4
#: Largest |correlation| of the Laplace covariance below which NUTS uses a diagonal
#: mass matrix (dense above: the K·µs0–K·βs ridge of a stick-slip fit).
DENSE_ABOVE = 0.3
#: Relative finite-difference step of the Hessian, in units of each variable's scale.
HESSIAN_STEP = 1e-4
#: Mean acceptance the NUTS step size is tuned to. Not PyMC's 0.8: PyMC's tuning at
#: 0.8 lands at ~0.84 (stick-slip recovery file, seeds 1 and 11), ours on its target, with
#: larger steps: a lone divergence at 1 seed in 8 at 0.8 (0.81 realised), none in 4 at
#: 0.85 (0.86–0.91 realised, ~5 gradients a draw against PyMC's 4.6).
TARGET_ACCEPT = 0.85
#: Pseudo-draws of the Laplace covariance in each tuning window's metric estimate
#: (50, PyMC's ``initial_weight`` here before, kept a poor Laplace covariance a third of
#: the last window's estimate: near_zero_friction's min ESS over seeds 1–4 at 2 × 500
#: draws was 163–425 with 50, 361–447 with 10, against PyMC's 322–523).
WARM_PRIOR_WEIGHT = 10
#: Pseudo-draws of Stan's regulariser (``1e-3·I``, :data:`.sampler.STAN_REGULARISER`) in
#: a cold start's window estimates (no Laplace warm start; the metric starts at the unit
#: matrix). Shrunk towards the unit matrix instead, with 10 pseudo-draws, a variance of
#: 1e-5 was estimated at 0.02: on the real k = 168 slider record (whose Laplace fails at
#: βs's mirror point) the step size fell to 2e-4, every other draw at the tree-depth cap,
#: min ESS 70 in 220 s; PyMC's pm.sample stepped 0.28.
COLD_PRIOR_WEIGHT = 5
#: A chain whose kept draws repeat the draw before them more often than this does not
#: move, and is restarted (:func:`restarting_chain`).
STUCK_FRACTION = 0.5
#: Tuning steps of a fit warm-started from an earlier one (``fit(..., warm_start=...)``):
#: the step size alone is adapted (Stan's dual averaging, from the earlier chain's step),
#: the metric kept. Measured on refits of stickslip.csv and of the default file (seeds
#: 1–3, 2 × 1000 draws): 25 or 50 steps left the step 10–35 % smaller than the cold fit's
#: (up to 16 500 gradients of draws against 12 900, and once a bulk ESS of 1465 against
#: 2015); from 100 steps on the step sizes, bulk ESS (1922–2371 against the cold fits'
#: 1818–2015), R-hat (≤ 1.006) and divergences (none) were the cold fit's, at 1600
#: gradients of tuning against 4400.
WARM_START_TUNE = 100


class EngineUnavailable(Exception):
    """The engine needs an optional package that is not installed."""


@contextlib.contextmanager
def paused_gc():
    """Pause Python's cyclic garbage collector for the duration of a fit.

    Building, compiling and sampling a PyMC model allocates millions of small
    objects, which triggers hundreds of generation-2 collections: measured,
    ~0.9 s of a 6 s default fit. Reference counting still frees everything
    acyclic; the collector runs again (and collects the cycles) on exit.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def quiet_pymc():
    """Silence PyMC's progress logging and known-harmless compile warnings."""
    logging.getLogger("pymc").setLevel(logging.ERROR)
    logging.getLogger("pytensor").setLevel(logging.ERROR)
    # The stick-time Op has a NumPy perform; Numba runs it in object mode, as intended.
    warnings.filterwarnings("ignore", message="Numba will use object mode")
    warnings.filterwarnings("ignore", message=".*We recommend running at least 4 chains")
    warnings.filterwarnings("ignore", message="QuadPotentialFullAdapt is an experimental")


# ---------------------------------------------------------------------------
# the unconstrained space: one raveled vector of the model's value variables
# ---------------------------------------------------------------------------


def _start_vectors(model, initvals, chains, layout):
    """Each chain's start as a raveled unconstrained vector (no jitter)."""
    starts = []
    for i in range(chains):
        overrides = (initvals[i % len(initvals)] if isinstance(initvals, list | tuple)
                     else initvals) or {}
        fn = make_initial_point_fn(model=model, overrides=overrides, jitter_rvs=set(),
                                   return_transformed=True)
        starts.append(ravel_point(fn(0), layout))
    return starts


def _reported_outputs(model):
    """Names and graphs of the free variables (constrained) and deterministics."""
    wanted = [rv.name for rv in model.free_RVs] + [d.name for d in model.deterministics]
    by_name = {v.name: v for v in model.unobserved_value_vars}
    names = [n for n in wanted if n in by_name]
    return names, [by_name[n] for n in names]


def _evaluate(fn, X):
    """Stack ``fn(x)`` over the rows of ``X``: list over outputs of (rows, ...) arrays."""
    rows = [fn(x) for x in X]
    return [np.stack([np.asarray(r[k]) for r in rows]) for k in range(len(rows[0]))]


def _batched_logp(model):
    """``X (n, d) ↦ logp`` vectorised over rows where the graph allows, else a loop."""
    (lp,), x = join_nonshared_inputs(model.initial_point(), [model.logp()], model.value_vars)
    X = pt.matrix("X")
    try:
        batched = vectorize_graph(lp, replace={x: X})
        fn = pytensor.function([X], batched, on_unused_input="ignore")
        return lambda A: np.asarray(fn(np.asarray(A, float)), float)
    except Exception:  # an Op without a vectorised form: evaluate point by point
        single = pytensor.function([x], lp, on_unused_input="ignore")
        return lambda A: np.array([float(single(a)) for a in np.asarray(A, float)])


# ---------------------------------------------------------------------------
# Laplace approximation (mode and inverse Hessian in the unconstrained space)
# ---------------------------------------------------------------------------


@dataclass
class Laplace:
    """Gaussian approximation ``N(mode, cov)`` of the posterior in the unconstrained space.

    Attributes
    ----------
    mode : ndarray (d,)
    cov : ndarray (d, d)
        Inverse of the Hessian of ``−logp`` at the mode.
    logp_mode : float
    evaluations : int
        Gradient evaluations spent (optimiser + Hessian).
    converged : bool
    names : list of str
        Value variables in raveled order (``K_interval__``...).
    """

    mode: np.ndarray
    cov: np.ndarray
    logp_mode: float
    evaluations: int
    converged: bool
    names: list

    @property
    def sd(self):
        return np.sqrt(np.diag(self.cov))


def _hessian(grad, x, scale):
    """Symmetrised central finite differences of the exact gradient."""
    d = len(x)
    H = np.empty((d, d))
    for j in range(d):
        h = HESSIAN_STEP * scale[j]
        e = np.zeros(d)
        e[j] = h
        H[:, j] = (grad(x + e) - grad(x - e)) / (2 * h)
    return 0.5 * (H + H.T)


def laplace_approximation(model, *, initvals=None, fn=None, max_iter=2000, x0=None) -> Laplace:
    """Mode of the posterior (SciPy's BFGS on ``−logp``) and the inverse Hessian there.

    ``scipy.optimize`` costs 0.11–0.21 s of import in a fit process (measured after a
    default fit's imports, loaded two-core machine); a NumPy BFGS written here to save
    it needed more gradient evaluations (55/84/108 on Rosenbrock d = 2/5/10 against
    SciPy's 39/60/83) and was replaced by SciPy's.

    Parameters
    ----------
    model : pymc.Model
    initvals : dict, optional
        Start of the optimiser (constrained or transformed names).
    fn : pytensor Function, optional
        A compiled ``x ↦ [logp, dlogp]`` (:func:`.unconstrained.logp_dlogp`; reused by
        the NUTS engine).
    max_iter : int
        BFGS iterations at most.
    x0 : ndarray, optional
        Start as a raveled unconstrained vector (instead of ``initvals``).

    Returns
    -------
    Laplace
        ``converged`` is False when the optimiser did not converge or the
        Hessian is not positive definite (then ``cov`` has its negative
        eigenvalues clipped to the positive ones' scale).
    """
    fn = logp_dlogp(model) if fn is None else fn
    layout = value_layout(model)
    if x0 is None:
        x0 = _start_vectors(model, [initvals or {}], 1, layout)[0]
    count = [0]

    def neg(x):
        count[0] += 1
        lp, g = fn(x)
        if not np.isfinite(lp):
            return 1e300, np.zeros_like(x)
        return -float(lp), -np.asarray(g, float)

    with np.errstate(all="ignore"):
        res = minimize(neg, x0, jac=True, method="BFGS",
                       options={"maxiter": max_iter, "gtol": 1e-6})
        x = res.x
        # BFGS's inverse-Hessian estimate gives each variable's scale for the step.
        scale = np.sqrt(np.clip(np.diag(np.atleast_2d(res.hess_inv)), 1e-16, None))
        H = _hessian(lambda y: neg(y)[1], x, scale)
        count[0] += 2 * len(x)
    lp_mode = -neg(x)[0]
    converged = bool(res.success or np.max(np.abs(res.jac) * scale) < 1e-3)
    evals, vecs = np.linalg.eigh(H) if np.all(np.isfinite(H)) else (None, None)
    if evals is None:
        cov, converged = np.diag(scale**2), False
    else:
        if np.any(evals <= 0):
            converged = False
            positive = evals[evals > 0]
            floor = positive.min() if positive.size else 1.0
            evals = np.where(evals > 0, evals, floor)
        cov = (vecs / evals) @ vecs.T
    return Laplace(mode=x, cov=0.5 * (cov + cov.T), logp_mode=float(lp_mode),
                   evaluations=count[0], converged=converged,
                   names=[name for name, _, _ in layout])


# ---------------------------------------------------------------------------
# building the tree from draws in the unconstrained space
# ---------------------------------------------------------------------------


def _observed_data(model):
    """``{observed variable: its values}``, copies (a reused model's ``pm.Data`` take the
    next dataset's values later)."""
    out = {}
    for rv in model.observed_RVs:
        value = model.rvs_to_values[rv]
        if isinstance(value, SharedVariable):
            out[rv.name] = np.array(value.get_value())
        else:
            out[rv.name] = np.array(value.data if hasattr(value, "data") else value.eval())
    return out


_REPORTED = weakref.WeakKeyDictionary()


def _reported_function(model):
    """``(names, X ↦ reported values of its rows)`` compiled once per model
    (:func:`_rows_function`): a template of :mod:`.reuse` is fitted many times, with its
    data in shared variables that the function reads at each call."""
    if model not in _REPORTED:
        names, outputs = _reported_outputs(model)
        _REPORTED[model] = (names, _rows_function(model, outputs))
    return _REPORTED[model]


def _rows_function(model, outputs):
    """``X (n, d) ↦ [each output's values at the n rows, (n, ...)]``, vectorised over the
    rows where the graph allows (``vectorize_graph``), else row by row (:func:`_evaluate`).

    One call for all the draws of a fit: 0.1 ms against 45 ms row by row for the 2000
    draws of ``stickslip.csv`` (~23 µs a call), the same values to the bit (compared on
    that file's and the default file's draws). An output that does not depend on ``x``
    comes back unbatched and is repeated over the rows.
    """
    outs, x = join_nonshared_inputs(model.initial_point(), outputs, model.value_vars)
    X = pt.matrix("X")
    try:
        batched = compile_function([X], vectorize_graph(outs, replace={x: X}),
                                   on_unused_input="ignore")
    except Exception:  # an Op without a vectorised form: evaluate row by row
        single = raveled_function(model, outputs)
        return lambda A: _evaluate(single, A)
    core = [o.type.ndim for o in outs]

    def evaluate(A):
        A = np.asarray(A, float)
        return [np.asarray(v) if np.ndim(v) > c else np.repeat(np.asarray(v)[None], len(A), 0)
                for v, c in zip(batched(A), core, strict=True)]

    return evaluate


def _dataset(values: dict, sample_dims: tuple):
    """An ``xarray.Dataset`` of ``values`` in ArviZ's layout: the sample dimensions first
    (``chain``, ``draw``), then ``<name>_dim_<i>``, each with integer coordinates.

    ``arviz_base.from_dict`` builds the same
    (``tests/inference/test_engines.py::test_trees_are_laid_out_as_arviz_lays_them_out``
    compares them), but importing ``arviz_base`` after a default fit's imports cost
    0.23–1.0 s (four runs on the loaded two-core machine; ``scipy.optimize`` 0.11–0.21 s
    in the same runs): its NumPyro module asks ``lazy_loader`` for JAX, whose absence
    is looked up through ``inspect.stack``, and that walk's ``inspect.getmodule`` grows
    with every module a fit has loaded (cProfile: all but 0.03 s of the import).
    """
    variables, coords = {}, {}
    for name, value in values.items():
        value = np.asarray(value)
        dims = list(sample_dims) + [f"{name}_dim_{i}"
                                    for i in range(value.ndim - len(sample_dims))]
        variables[name] = (dims, value)
        for dim, size in zip(dims, value.shape, strict=True):
            coords.setdefault(dim, np.arange(size))
    return xr.Dataset(variables, coords=coords)


def _tree_from_unconstrained(model, X, chains, *, engine, sample_stats=None, attrs=None):
    """DataTree (posterior, observed_data[, sample_stats]) from draws ``X (chains·draws, d)``."""
    names, fn = _reported_function(model)
    values = fn(X)
    draws = len(X) // chains
    posterior = {n: v.reshape((chains, draws) + v.shape[1:]) for n, v in zip(names, values,
                                                                              strict=True)}
    groups = {"posterior": _dataset(posterior, ("chain", "draw")),
              "observed_data": _dataset(_observed_data(model), ())}
    if sample_stats:
        groups["sample_stats"] = _dataset(
            {k: np.reshape(v, (chains, draws) + np.shape(v)[1:])
             for k, v in sample_stats.items()}, ("chain", "draw"))
    tree = xr.DataTree.from_dict(groups)
    tree["posterior"].attrs.update({"inference_library": f"janssen:{engine}",
                                    **(attrs or {})})
    return tree


# ---------------------------------------------------------------------------
# the engines
# ---------------------------------------------------------------------------


def _trusted(fn):
    """``fn`` (a PyTensor ``Function``, :func:`.unconstrained.logp_dlogp`) with its input
    checks off (its public ``trust_input``).

    The checks and copies of every input cost 5 µs of a 15–50 µs gradient here and
    ~10 % of an SBC run's CPU (cProfile: ``_validate_inputs`` on 356 000 calls of 60
    column simulations). Every caller here passes a contiguous float64 vector of
    the raveled layout (NUTS its draws, the optimiser and the warm start NumPy
    vectors).
    """
    fn.trust_input = True
    return fn


def stuck_fraction(X) -> float:
    """Fraction of a chain's draws ``X (draws, d)`` equal to the draw before them.

    A NUTS transition returns its start only when no point of its trajectory is
    drawn instead; with Stan's biased progressive sampling that is rare (a few per
    cent of transitions on this project's posteriors), except where every
    trajectory diverges at the first step: the chain then never moves.
    """
    X = np.asarray(X)
    if len(X) < 2:
        return 0.0
    return float(np.mean(np.all(X[1:] == X[:-1], axis=1)))


def restarting_chain(f, starts, *, seed, chain, **options):
    """One NUTS chain (:func:`.sampler.nuts_chain`), restarted from the next of ``starts``
    when it does not move.

    A chain is restarted when more than :data:`STUCK_FRACTION` of its kept draws
    repeat the draw before them, or when its initial step-size search fails
    (:class:`.sampler.StepSizeSearchError`). Seeds 1160 and 1170 of the gap study's
    K_moves case had a ``shared`` chain at one point for all 500 draws (641
    divergences): a start, drawn from the Laplace approximation, from which every
    trajectory diverged at the tuned step size. The first attempt's generator is
    ``default_rng([seed, chain, 0x4E75])`` (a chain that moves gives the draws it
    always gave); attempt ``a`` appends ``a``. The last attempt is kept as it is (its
    divergences and R-hat then fail the diagnostics).

    Returns
    -------
    X, stats, info
        As :func:`.sampler.nuts_chain`'s; ``info["restarts"]`` counts the restarts.
    """
    for attempt, x0 in enumerate(starts):
        rng = np.random.default_rng([seed, chain, 0x4E75] + ([attempt] if attempt else []))
        last = attempt + 1 == len(starts)
        try:
            X, stats, info = nuts_chain(f, x0, rng=rng, **options)
        except StepSizeSearchError:
            if last:
                raise
            continue
        if last or stuck_fraction(X) <= STUCK_FRACTION:
            return X, stats, {**info, "restarts": attempt}
    raise ValueError("restarting_chain needs at least one start")


def adaptation_of(model, infos) -> dict:
    """What a warm start needs of a NUTS fit: each chain's adapted step size and inverse
    mass matrix (:func:`.sampler.nuts_chain`'s ``info``), and the layout of the
    unconstrained vector they refer to (:func:`.unconstrained.value_layout`)."""
    return {"engine": "nuts", "layout": [(name, shape) for name, shape, _ in value_layout(model)],
            "chains": [{"step_size": float(i["step_size"]),
                        "inverse_mass": np.array(i["inverse_mass"])} for i in infos]}


def check_warm_start(adaptation, model, engine) -> None:
    """Refuse a warm start that does not fit ``model`` sampled by ``engine``.

    Raises
    ------
    ValueError
        One line: the engine is not ``nuts`` (the earlier fit's or this one's: only our
        NUTS keeps and takes an adaptation), or the earlier fit's parameters differ
        (names, shapes: another design), so its metric would mean nothing here.
    """
    if engine != "nuts":
        raise ValueError(f"warm_start: a fit with engine {engine!r} takes no warm start "
                         "(only engine 'nuts' does)")
    if not adaptation or adaptation.get("engine") != "nuts":
        raise ValueError("warm_start: the earlier fit was not sampled by engine 'nuts', "
                         "so it holds no adapted step size and metric to start from")
    here = sorted((name, shape) for name, shape, _ in value_layout(model))
    earlier = sorted((n, tuple(s)) for n, s in adaptation["layout"])
    if earlier != here:
        def names(layout):
            # the parameters' own names: PyMC calls a transformed value "<name>_<transform>__"
            return ", ".join(f"{re.sub(r'_[a-z]+__$', '', n)}{list(s) if s else ''}"
                             for n, s in layout)

        raise ValueError(f"warm_start: the earlier fit is of another design (parameters "
                         f"{names(earlier)}; this model: {names(here)})")


def adaptation_in_layout(adaptation, layout) -> list:
    """Each chain's ``{"step_size", "inverse_mass"}`` of ``adaptation`` with the inverse
    mass matrix's rows and columns in the order of ``layout`` (:func:`value_layout`).

    Two models of one design can order their value variables differently (a fresh
    model and the frozen template of :mod:`.reuse`); the metric follows the names.
    ``adaptation`` has passed :func:`check_warm_start`.
    """
    offsets, i = {}, 0
    for name, shape in adaptation["layout"]:
        size = int(np.prod(shape, dtype=int))
        offsets[name] = np.arange(i, i + size)
        i += size
    order = np.concatenate([offsets[name] for name, _, _ in layout])
    out = []
    for chain in adaptation["chains"]:
        m = np.asarray(chain["inverse_mass"])
        out.append({"step_size": chain["step_size"],
                    "inverse_mass": m[np.ix_(order, order)] if m.ndim == 2 else m[order]})
    return out


def _nuts(model, *, draws, tune, chains, seed, initvals, target_accept=None, fn=None,
          warm_start=None):
    target_accept = TARGET_ACCEPT if target_accept is None else target_accept
    tune_asked = tune
    t0 = time.perf_counter()
    fn = _trusted(logp_dlogp(model) if fn is None else fn)  # a refit reuses a compiled fn
    layout = value_layout(model)
    # Every chain starts where the log density is finite: a jittered start can cross a
    # bound of the support that a constraint of the data sets (a column stick-slip F_min
    # level above a row's F_max), and a chain cannot leave it.
    given = _start_vectors(model, initvals or [{}], max(chains, len(initvals or [{}])),
                           layout)
    finite = [x for x in given if np.isfinite(fn(x)[0])]
    first = finite[0] if finite else given[0]
    compile_s = time.perf_counter() - t0
    lap = None
    try:
        lap = laplace_approximation(model, x0=first, fn=fn)
    except Exception:  # an optimiser failure only loses the warm start
        lap = None
    rng = np.random.default_rng([seed, 0x4E75])
    n = len(first)
    if lap is not None and lap.converged:
        # Independent draws from the Laplace approximation, kept where logp is finite.
        L = np.linalg.cholesky(lap.cov + 1e-300 * np.eye(n))
        starts = []
        for _ in range(chains):
            for _attempt in range(20):
                x = lap.mode + L @ rng.standard_normal(n)
                if np.isfinite(fn(x)[0]):
                    break
            else:
                x = lap.mode
            starts.append(x)
        sd = lap.sd
        corr = lap.cov / np.outer(sd, sd)
        # dense where the Laplace correlations are strong (the K·µs0–K·βs ridge of a
        # stick-slip fit); nearly uncorrelated, a diagonal metric is as good and cheaper
        dense = np.max(np.abs(corr - np.eye(n))) > DENSE_ABOVE
        inverse_mass, prior_weight = (lap.cov.copy() if dense else sd**2), WARM_PRIOR_WEIGHT
        shrink_target = None  # the Laplace covariance itself
        tune = WARM_TUNE if tune is None else tune
    else:
        starts = [x if np.isfinite(fn(x)[0]) else first for x in given[:chains]]
        inverse_mass, prior_weight = np.ones(n), COLD_PRIOR_WEIGHT
        shrink_target = STAN_REGULARISER * np.ones(n)
        tune = draws if tune is None else tune
    per_chain = [{"inverse_mass": inverse_mass}] * len(starts)
    if warm_start is not None:
        # an earlier fit's adaptation (check_warm_start): chain c takes that fit's chain
        # c (modulo its number of chains), its metric kept and its step size tuned
        # alone, from these data's own starts
        earlier = adaptation_in_layout(warm_start, layout)
        per_chain = [{**earlier[c % len(earlier)], "adapt_metric": False}
                     for c in range(len(starts))]
        tune = WARM_START_TUNE if tune_asked is None else tune_asked
    sample_start = time.perf_counter()
    gradient = fn
    X, stats, restarts, infos = [], [], [], []
    for chain, x0 in enumerate(starts):
        # a restart from the centre: the Laplace mode, or the chain's own start when cold
        fallback = lap.mode if lap is not None and lap.converged else x0
        draws_c, stats_c, info_c = restarting_chain(
            gradient, [x0, fallback], seed=seed, chain=chain, draws=draws, tune=tune,
            prior_weight=prior_weight, target_accept=target_accept,
            shrink_target=shrink_target, **per_chain[chain])
        X.append(draws_c)
        stats.append(stats_c)
        restarts.append(info_c["restarts"])
        infos.append(info_c)
    sample_stats = {k: np.concatenate([s[k] for s in stats]) for k in stats[0]}
    tree_start = time.perf_counter()
    tree = _tree_from_unconstrained(model, np.concatenate(X), chains, engine="nuts",
                                    sample_stats=sample_stats,
                                    attrs={"tuning_steps": tune})
    info = {"compile_s": compile_s, "laplace_s": sample_start - t0 - compile_s,
            "sampling_s": time.perf_counter() - sample_start, "cores": 1, "tune": tune,
            "warm_start": bool(lap is not None and lap.converged),
            # started from an earlier fit's step sizes and metrics (fit(warm_start=...))
            "warm_started_from_fit": warm_start is not None,
            "restarted_chains": sum(r > 0 for r in restarts),
            # where a fit's sampling time goes (inference/validation/bench_refit.py): the
            # last attempt of each chain (a restarted chain's first is not counted)
            "tree_s": time.perf_counter() - tree_start,
            "tune_s": sum(i["tune_s"] for i in infos),
            "draws_s": sum(i["draws_s"] for i in infos),
            "sampling_cpu_s": sum(i["tune_cpu_s"] + i["draws_cpu_s"] for i in infos),
            "tune_gradients": sum(i["tune_gradients"] for i in infos),
            "draws_gradients": int(np.sum(sample_stats["n_steps"])),
            "laplace_evaluations": lap.evaluations if lap is not None else 0,
            "adaptation": adaptation_of(model, infos)}
    return tree, info


_NUTPIE_COMPILED = weakref.WeakKeyDictionary()


@dataclass
class _NutpieStart:
    """Where nutpie's chains start: ``centre + scale·z`` per value variable (the
    unconstrained space), ``z`` standard normal from a generator that PyMC's initial
    point function reseeds at each chain's seed; ``centre`` and ``scale`` are shared
    variables set at each fit (the Laplace mode and sds)."""

    centre: dict
    scale: dict

    def set(self, layout, centre, scale):
        for (name, _, _), c, s in zip(layout, unravel_point(centre, layout).values(),
                                      unravel_point(scale, layout).values(), strict=True):
            self.centre[name].set_value(np.asarray(c, float))
            self.scale[name].set_value(np.asarray(s, float))


def _nutpie_model(nutpie, model):
    """nutpie's compiled model of ``model`` and its :class:`_NutpieStart`, compiled once
    per model and given the model's current data: ``compile_pymc_model`` (~10–40 s of
    Numba) for the first fit, then ``with_data`` with the values of its ``pm.Data``
    variables, so that a model whose data were swapped by ``pm.set_data`` refits
    without compiling again.

    The start is given as ``compile_pymc_model``'s ``initial_points`` (expressions of
    shared variables, no jitter of PyMC's): nutpie 0.16's ``sample`` ignores
    ``init_mean`` for a PyMC model, whose chains start at PyMC's support point with a
    ±1 jitter in the unconstrained space. On data/stickslip.csv that is an F_min level
    of 0 N (its Flat anchor's support point) against the data's 6.92 N, a log density
    of about −2·10⁷: nutpie's chains stayed there through 1000 tuning steps (657
    divergences, f_min 0.0008 ± 0.001 N), the xfail its reference test carried."""
    if model not in _NUTPIE_COMPILED:
        layout = value_layout(model)
        start = _NutpieStart(
            centre={n: pytensor.shared(np.zeros(shape), name=f"{n}_start")
                    for n, shape, _ in layout},
            scale={n: pytensor.shared(np.zeros(shape), name=f"{n}_start_sd")
                   for n, shape, _ in layout})
        rng = pytensor.shared(np.random.default_rng(0), name="nutpie_start_rng")
        points = {n: start.centre[n] + start.scale[n] * pt.random.normal(0, 1, size=shape,
                                                                          rng=rng)
                  for n, shape, _ in layout}
        _NUTPIE_COMPILED[model] = (nutpie.compile_pymc_model(
            model, initial_points=points, jitter_rvs=set()), start)
    compiled, start = _NUTPIE_COMPILED[model]
    for v in model.data_vars:
        if hasattr(v, "get_value"):
            try:
                compiled = compiled.with_data(**{v.name: v.get_value()})
            except KeyError:  # data none of nutpie's compiled functions reads
                continue
    return compiled, start


def _nutpie(model, *, draws, tune, chains, seed, initvals, target_accept=None, fn=None):
    """nutpie's NUTS, warm-started as ours is: the chains start at independent normal
    draws about the Laplace mode with its sds (:func:`_nutpie_model`), or all at the
    first finite start when the Laplace approximation failed; ``target_accept`` as
    for ``nuts`` (default :data:`TARGET_ACCEPT`)."""
    try:
        # local: nutpie is an optional extra (pip install janssen[nutpie])
        import nutpie
    except ImportError:
        raise EngineUnavailable("engine nutpie needs the optional package nutpie "
                                "(pip install 'janssen[nutpie]')") from None
    target_accept = TARGET_ACCEPT if target_accept is None else target_accept
    t0 = time.perf_counter()
    compiled, start = _nutpie_model(nutpie, model)
    # our compiled logp, ∇logp for the finite-start check and the Laplace warm start
    # (None when run_engine is called without one: it crashed here before)
    fn = _trusted(logp_dlogp(model) if fn is None else fn)
    compile_s = time.perf_counter() - t0
    layout = value_layout(model)
    # Every chain starts where the log density is finite: a jittered start can cross a
    # bound of the support that a constraint of the data sets (a column stick-slip F_min
    # level above a row's F_max), and a chain cannot leave it.
    given = _start_vectors(model, initvals or [{}], max(chains, len(initvals or [{}])),
                           layout)
    finite = [x for x in given if np.isfinite(fn(x)[0])]
    first = finite[0] if finite else given[0]
    try:
        lap = laplace_approximation(model, x0=first, fn=fn)
    except Exception:  # an optimiser failure only loses the warm start
        lap = None
    warm = lap is not None and lap.converged
    if warm:
        start.set(layout, lap.mode, lap.sd)
    else:
        start.set(layout, first, np.zeros_like(first))
    tree = nutpie.sample(compiled, draws=draws, tune=draws if tune is None else tune,
                         chains=chains, seed=seed, progress_bar=False, save_warmup=False,
                         target_accept=target_accept)
    stats = tree["sample_stats"].to_dataset()
    if "maxdepth_reached" in stats and "reached_max_treedepth" not in stats:
        # ArviZ's (and our) name of the statistic, so that the diagnostics read it
        stats = stats.rename({"maxdepth_reached": "reached_max_treedepth"})
        tree["sample_stats"] = xr.DataTree(stats)
    for name in ("warmup_posterior", "warmup_sample_stats"):
        if name in tree.children:
            del tree[name]
    return tree, {"compile_s": compile_s, "warm_start": warm,
                  "laplace_s": time.perf_counter() - t0 - compile_s}


def _laplace(model, *, draws, chains, seed, initvals, fn=None):
    t0 = time.perf_counter()
    fn = _trusted(logp_dlogp(model) if fn is None else fn)
    compile_s = time.perf_counter() - t0
    lap = laplace_approximation(model, initvals=(initvals or [{}])[0], fn=fn)
    rng = np.random.default_rng([seed, 0x1A9])
    L = np.linalg.cholesky(lap.cov)
    X = lap.mode + rng.standard_normal((chains * draws, len(lap.mode))) @ L.T
    tree = _tree_from_unconstrained(model, X, chains, engine="laplace",
                                    attrs={"laplace_converged": int(lap.converged)})
    return tree, {"compile_s": compile_s, "evaluations": lap.evaluations,
                  "converged": lap.converged}


def _advi(model, *, draws, chains, seed, initvals, iterations=None, warm=True):
    t0 = time.perf_counter()
    layout = value_layout(model)
    kwargs = {"start": (initvals or [{}])[0]}
    if warm:
        # Mean field started at the Laplace mode and sds: ADVI then only corrects the
        # Gaussian, with a step (1e-4 in the unconstrained space) below the posterior sds.
        try:
            lap = laplace_approximation(model, initvals=kwargs["start"])
        except Exception:
            lap = None
        if lap is not None and lap.converged:
            kwargs = {"start": unravel_point(lap.mode, layout),
                      "start_sigma": unravel_point(lap.sd, layout),
                      "obj_optimizer": pm.adagrad_window(learning_rate=ADVI_WARM_RATE)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        approx = pm.fit(n=iterations or ADVI_ITERATIONS, method="advi", model=model,
                        random_seed=seed, progressbar=False, **kwargs)
    # Draws in the unconstrained space, mapped like the other engines' draws.
    mu, sd = _mean_field(approx, layout)
    rng = np.random.default_rng([seed, 0xAD51])
    X = mu + sd * rng.standard_normal((chains * draws, len(mu)))
    hist = np.asarray(approx.hist, float)
    tree = _tree_from_unconstrained(model, X, chains, engine="advi",
                                    attrs={"advi_iterations": len(hist),
                                           "advi_final_loss": float(np.mean(hist[-100:])),
                                           "advi_warm_start": int("start_sigma" in kwargs)})
    return tree, {"fit_s": time.perf_counter() - t0, "iterations": len(hist),
                  "warm_start": "start_sigma" in kwargs}


def _mean_field(approx, layout):
    """The mean-field mean and sd in this module's raveled order."""
    group = approx.groups[0]
    mean, std = group.mean.eval(), group.std.eval()
    mu, sd = [], []
    for name, _, _ in layout:
        _, slc, _, _ = group.ordering[name]
        mu.append(mean[slc])
        sd.append(std[slc])
    return np.concatenate(mu), np.concatenate(sd)


@dataclass
class GridQuadrature:
    """A posterior on a grid: points, normalised weights, reported values.

    Attributes
    ----------
    points : ndarray (N, d)
        Grid points in the unconstrained space.
    weights : ndarray (N,)
        ``exp(logp)`` normalised to sum 1.
    values : dict
        Name → (N, ...) values of the free variables and deterministics.
    edge_mass : float
        Largest weight on the grid's boundary relative to the largest
        weight (the truncation check; < 1e-8 means the grid holds the mass).
    laplace : Laplace
    """

    points: np.ndarray
    weights: np.ndarray
    values: dict
    edge_mass: float
    laplace: Laplace

    def moments(self):
        """``{name: (mean, sd)}`` of the scalar values, by quadrature."""
        return weighted_moments(self.values, self.weights)


def weighted_moments(values: dict, weights) -> dict:
    """``{name: (mean, sd)}`` of scalar entries of ``values`` under ``weights``."""
    out = {}
    for name, v in values.items():
        if v.ndim != 1:
            continue
        mean = float(np.sum(weights * v))
        out[name] = (mean, float(np.sqrt(max(np.sum(weights * (v - mean) ** 2), 0.0))))
    return out


def grid_quadrature(model, *, points_per_dim=None, initvals=None, half_width=GRID_HALF_WIDTH,
                    with_values=True) -> GridQuadrature:
    """Dense quadrature of the posterior (at most :data:`GRID_MAX_DIM` dimensions).

    The grid is ``mode + L z`` with ``L`` the Cholesky factor of the Laplace
    covariance and ``z`` on ``[−half_width, half_width]^d``: a linear map, so
    every point carries the same volume and the weights are ``exp(logp)``.
    If the boundary still carries weight above 1e-8 of the peak the half
    width is doubled (twice at most).

    Raises
    ------
    UsageError
        If the model has more than :data:`GRID_MAX_DIM` free dimensions.
    """
    layout = value_layout(model)
    d = sum(size for _, _, size in layout)
    if d > GRID_MAX_DIM:
        names = ", ".join(name for name, _, _ in layout)
        raise UsageError(f"engine grid needs at most {GRID_MAX_DIM} free (unconstrained) "
                         f"variables; this model has {d} ({names}): use nuts, laplace or advi")
    n = points_per_dim or GRID_POINTS[d]
    lap = laplace_approximation(model, initvals=initvals)
    L = np.linalg.cholesky(lap.cov)
    logp = _batched_logp(model)
    for _ in range(3):
        axis = np.linspace(-half_width, half_width, n)
        Z = np.stack(np.meshgrid(*([axis] * d), indexing="ij"), axis=-1).reshape(-1, d)
        X = lap.mode + Z @ L.T
        with np.errstate(all="ignore"):
            lp = logp(X)
        lp = np.where(np.isfinite(lp), lp, -np.inf)
        w = np.exp(lp - lp.max())
        edge = np.any(np.abs(Z) >= half_width * (1 - 1e-12), axis=1)
        edge_mass = float(w[edge].max()) if edge.any() else 0.0
        if edge_mass < 1e-8:
            break
        half_width *= 2
    w = w / w.sum()
    values = {}
    if with_values:
        keep = w > 1e-14 * w.max()  # negligible points add nothing to any moment
        names, fn = _reported_function(model)
        evaluated = fn(X[keep])
        for name, v in zip(names, evaluated, strict=True):
            full = np.zeros((len(X),) + v.shape[1:])
            full[keep] = v
            values[name] = full
    return GridQuadrature(points=X, weights=w, values=values, edge_mass=edge_mass, laplace=lap)


def _grid(model, *, draws, chains, seed, initvals, points_per_dim=None):
    grid = grid_quadrature(model, points_per_dim=points_per_dim,
                           initvals=(initvals or [{}])[0], with_values=False)
    rng = np.random.default_rng([seed, 0x6121D])
    index = rng.choice(len(grid.weights), size=chains * draws, p=grid.weights)
    tree = _tree_from_unconstrained(model, grid.points[index], chains, engine="grid",
                                    attrs={"grid_points": len(grid.weights),
                                           "grid_edge_mass": grid.edge_mass})
    return tree, {"grid_points": len(grid.weights), "edge_mass": grid.edge_mass}


def _without(options, *names):
    return {k: v for k, v in options.items() if k not in names}


def run_engine(model, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
               initvals=None, **options):
    """Sample (or approximate) the posterior of ``model`` with ``engine``.

    Parameters
    ----------
    model : pymc.Model
    engine : str
        One of :data:`ENGINES`.
    draws, chains : int
        Draws per chain (for the approximations: independent draws, shaped
        as ``chains × draws`` so that every summary works unchanged).
    tune : int, optional
        NUTS tuning steps; default :data:`WARM_TUNE` after a converged
        Laplace warm start, else ``draws``; nutpie: ``draws``.
    seed : int
        Seed of every random number used, for reproducible output.
    initvals : list of dict, optional
        Starting point of each chain ``{variable: value}`` (constrained
        space); the optimisers start from the first.
    **options
        Engine budgets: ``iterations`` and ``warm`` (advi), ``points_per_dim`` (grid),
        ``target_accept`` (nuts and nutpie; default :data:`TARGET_ACCEPT`), ``fn`` (nuts,
        nutpie's Laplace warm start and laplace: a
        compiled :func:`.unconstrained.logp_dlogp` of ``model`` to reuse, as
        :func:`.reuse.compiled_spec` gives; other engines ignore it), ``warm_start``
        (nuts: an earlier run's ``adaptation``, :func:`adaptation_of`, as a
        ``FitResult.adaptation`` keeps it, checked by :func:`check_warm_start`; each
        chain then keeps that run's metric and tunes its step size alone for ``tune``
        steps, :data:`WARM_START_TUNE` by default, from this fit's own Laplace starts).

    Returns
    -------
    tree : xarray.DataTree
        ``posterior`` and ``observed_data`` (and ``sample_stats`` for MCMC).
    timing : dict
        ``sample_s``: seconds spent in the engine (compilation included), and
        engine details (``compile_s``, ``cores``, ``tune``...); nuts adds
        ``adaptation`` (:func:`adaptation_of`: what a later fit's ``warm_start`` takes)
        and ``warm_started_from_fit``.

    Raises
    ------
    EngineUnavailable
        nutpie is not installed, or the engine name is unknown.
    UsageError
        The grid engine on a model with more than :data:`GRID_MAX_DIM` dimensions.
    """
    quiet_pymc()
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*object mode")
        if engine == "nuts":
            tree, info = _nuts(model, draws=draws, tune=tune, chains=chains, seed=seed,
                               initvals=initvals, **options)
        elif engine == "nutpie":
            tree, info = _nutpie(model, draws=draws, tune=tune, chains=chains, seed=seed,
                                 initvals=initvals, **options)
        elif engine == "laplace":
            tree, info = _laplace(model, draws=draws, chains=chains, seed=seed,
                                  initvals=initvals, fn=options.get("fn"))
        elif engine == "advi":
            tree, info = _advi(model, draws=draws, chains=chains, seed=seed,
                               initvals=initvals, **_without(options, "fn"))
        elif engine == "grid":
            tree, info = _grid(model, draws=draws, chains=chains, seed=seed,
                               initvals=initvals, **_without(options, "fn"))
        else:
            raise EngineUnavailable(f"unknown engine {engine!r}; use one of "
                                    f"{', '.join(ENGINES)}")
    return tree, {"sample_s": time.perf_counter() - start, **info}

