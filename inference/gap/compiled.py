"""One compiled model per law: a refit under another prior width or anchor costs sampling only.

:func:`compile_law` builds the model of one column law once and compiles
what every fit of it needs: ``logp, ∇logp`` (for NUTS and its Laplace warm
start), the pointwise log-likelihood of every observed variable and the
forward transforms (for LOO). What the sensitivity analysis changes lives in
PyTensor shared variables of that one graph:

- a prior width: ``prior_scale_<name>``, a factor on the sd of the prior of
  ``K``, ``K_dyn`` or ``kappa``. The model holds the extra term
  ``log π(θ; sd·s) − log π(θ; sd)`` (a ``pm.Potential``), exactly 0 at
  ``s = 1``, so that its log density is that of the prior scaled by ``s``;
- the anchor of K(V) in ``K_moves``: ``k_anchor_decades`` =
  log10(V_anchor/V_ref) (:func:`janssen.models.scenes.k_anchor_velocity`);
- the observed values: the model is built with its observations as ``pm.Data``
  (``build_model(..., observed_as_data=True)``, ``<obs name>_observed``), beside
  the rows' covariates, which are ``pm.Data`` already. :func:`use_datasets` puts
  another dataset of the same design (the simulation study's) into them with
  ``pm.Model.set_data`` and its start values with ``pm.Model.set_initval``: a
  new dataset costs sampling only, and the Numba kernels, whose cache key
  would hold constant observations, are the same for every dataset.

Compiled only when needed: moment matching's batched ``logp`` (a LOO with a
Pareto k above ``good_k``) on first use, then kept (:func:`batched_logp`).

:func:`sample_law` sets those values, samples with the compiled function and
adds the ``log_likelihood`` group; it returns a
:class:`janssen.inference.fitting.FitResult` without the posterior
predictive and adequacy groups that ``janssen fit`` adds (the gap reads
neither).
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
import xarray as xr
from janssen.models.priors import Prior
from janssen.models.scenes import build_model
from pytensor.compile.sharedvalue import SharedVariable
from pytensor.graph.replace import vectorize_graph

from ..engines import EngineUnavailable, paused_gc, run_engine
from ..errors import UsageError
from ..fitting import FitResult
from ..pooling.report import run_summaries
from ..summary import diagnostics, summarize
from ..unconstrained import (
    forward_transforms,
    logp_dlogp,
    ravel_draws,
    raveled_columns,
    to_unconstrained,
    value_layout,
)

__all__ = ["SCALABLE", "CompiledLaw", "compile_law", "use_datasets",
           "batched_logp", "prior_scaling_terms", "sample_law", "unconstrained_draws"]


#: Parameters whose prior width the sensitivity analysis scales (shared factors).
SCALABLE = ("K", "K_dyn", "kappa")

SAMPLE_DIMS = ("chain", "draw")


@dataclass
class CompiledLaw:
    """A built model of one law with its compiled functions and shared settings."""

    law: str
    spec: object
    fn: object
    loglik: object
    forward: dict
    value_names: list
    scales: dict = field(default_factory=dict)
    inputs: list = field(default_factory=list)
    compile_s: float = 0.0
    anchor_built: float | None = None
    settings: dict = field(default_factory=dict)
    logp_batched: object = None
    prior_scaling: object = None
    datasets_used: int = 1

    @property
    def anchor(self):
        """The shared ``k_anchor_decades`` (K_moves), or None."""
        return self.spec.shared.get("k_anchor_decades")


def _prior_scale_terms(spec):
    """Add ``log π(θ; s·sd) − log π(θ; sd)`` for each scalable prior; return the factors."""
    scales = {}
    with spec.model:
        for name in SCALABLE:
            prior = spec.priors.get(name)
            if prior is None or "sigma" not in prior.args or name not in spec.model:
                continue
            s = pytensor.shared(1.0, name=f"prior_scale_{name}")
            args = dict(prior.args)
            wide = Prior(prior.dist, {**args, "sigma": args["sigma"] * s})
            value = spec.model[name]
            pm.Potential(f"prior_scaling_{name}",
                         pm.logp(getattr(pm, wide.dist).dist(**wide.args), value)
                         - pm.logp(prior.pymc_dist(), value))
            scales[name] = s
    return scales


def _loglik_function(model, scales):
    """Batched pointwise log-likelihood and prior-scaling terms, compiled together.

    Returns ``(names, loglik, scaling)``: ``loglik`` maps unconstrained draws
    (n, d) to ``[(n, rows)]`` per observed variable (sorted ``names``);
    ``scaling`` to ``[(n,)]``, the ``prior_scaling_<name>`` Potentials of
    ``scales`` at the factors their shared variables hold when called
    (:func:`prior_scaling_terms`). One function for both: a second compile of
    the few Potential nodes cost ~0.3 s a law.
    """
    q = pt.dmatrix("q")
    replace = raveled_columns(model, q)
    names = sorted(rv.name for rv in model.observed_RVs)
    terms = model.logp(vars=[model[n] for n in names], sum=False)
    terms = [vectorize_graph(t, replace).reshape((q.shape[0], -1)) for t in terms]
    potentials = model.replace_rvs_by_values([model[f"prior_scaling_{n}"] for n in scales])
    scaling = [pt.broadcast_to(vectorize_graph(t, replace), (q.shape[0],)) for t in potentials]
    f = pytensor.function([q], terms + scaling)
    n = len(terms)
    return names, (lambda x: f(x)[:n]), (lambda x: f(x)[n:])


def compile_law(datasets, law, *, priors, fixed, constants, pool=()) -> CompiledLaw:
    """Build the model of ``law`` once and compile what its fits need (``pool``: the
    parameters with one value per run, :func:`janssen.models.scenes.build_model`)."""
    start = time.perf_counter()
    with paused_gc():
        try:
            spec = build_model(datasets, priors=dict(priors), fixed=dict(fixed),
                               constants=constants, column_law=law, observed_as_data=True,
                               pool=tuple(pool))
        except ValueError as err:
            raise UsageError(str(err)) from None
        scales = _prior_scale_terms(spec)
        fn = logp_dlogp(spec.model)
        names, loglik, scaling = _loglik_function(spec.model, scales)
        forward = forward_transforms(spec.model, batch_ndim=len(SAMPLE_DIMS))
    anchor = spec.shared.get("k_anchor_decades")
    return CompiledLaw(law=law, spec=spec, fn=fn, loglik=(names, loglik), forward=forward,
                       prior_scaling=scaling,
                       value_names=[v.name for v in spec.model.value_vars], scales=scales,
                       inputs=[str(ds.path) for ds in datasets],
                       compile_s=time.perf_counter() - start,
                       anchor_built=None if anchor is None else float(anchor.get_value()),
                       settings={"priors": dict(priors), "fixed": dict(fixed),
                                 "constants": constants, "pool": tuple(pool)})


def _design(spec) -> dict:
    """What must not change for a compiled law to take other data: the variables,
    the priors, the fixed values, the names of the model's data and every column of
    the observed rows but the observation itself. An observation that is not
    ``pm.Data`` (values holding a NaN stay a constant of the graph) is part of the
    design too: :func:`use_datasets` cannot swap it."""
    model = spec.model
    rows = {name: frame.drop(columns=[c for c in _OBSERVED_COLUMNS if c in frame])
            for name, frame in spec.observed.items() if hasattr(frame, "drop")}
    values = {rv.name: model.rvs_to_values[rv] for rv in model.observed_RVs}
    return {"values": [v.name for v in model.value_vars],
            "observed": {name: tuple(v.type.shape) for name, v in values.items()},
            "constant observations": {name: np.asarray(v.data).tolist()
                                      for name, v in values.items()
                                      if not isinstance(v, SharedVariable)},
            "data": sorted(d.name for d in model.data_vars),
            "priors": {k: str(v) for k, v in spec.priors.items()},
            "fixed": dict(spec.fixed), "parameters": list(spec.parameters),
            # a pooled parameter's runs and which of them are centred shape its variables
            "pool": None if spec.pool is None else {
                n: [bool(c) for c in spec.pool.centred[n]] for n in spec.pool.names},
            "rows": {k: (list(f.columns), f.to_numpy().tolist()) for k, f in rows.items()}}


#: The measured columns of the gap's files (the rest of a row is its design).
_OBSERVED_COLUMNS = ("force_N", "mu", "friction_force_N", "tilt_deg")


def use_datasets(cl: CompiledLaw, datasets) -> CompiledLaw:
    """``cl`` fitted to ``datasets``, another dataset of the same design: no compile.

    The datasets' model is built (cheap: no compilation) for its spec (data
    frames, data-driven start values); if its design (:func:`_design`)
    differs from ``cl``'s, a :class:`ValueError` says so. Its data (observations
    and covariates, ``pm.Data``) go into ``cl``'s model through ``set_data``, its
    start values through ``set_initval``. ``cl`` itself is updated and returned
    (its earlier data are gone).
    """
    s = cl.settings
    spec = build_model(datasets, priors=dict(s["priors"]), fixed=dict(s["fixed"]),
                       constants=s["constants"], column_law=cl.law, observed_as_data=True,
                       pool=s.get("pool", ()))
    if _design(spec) != _design(cl.spec):
        raise ValueError(f"{cl.law}: these files are not of the design the model was "
                         "compiled for (other rows, variables or priors)")
    template = cl.spec.model
    for data in spec.model.data_vars:
        template.set_data(data.name, data.get_value())
    for rv in spec.model.free_RVs:
        template.set_initval(template[rv.name], spec.model.rvs_to_initial_values.get(rv))
    cl.spec = dataclasses.replace(spec, model=template, shared=cl.spec.shared)
    cl.inputs = [str(ds.path) for ds in datasets]
    cl.datasets_used += 1
    return cl


def batched_logp(cl: CompiledLaw):
    """Compiled ``(n, d) unconstrained draws ↦ (n,)`` log density (with Jacobian),
    built on first use and kept: moment matching (:mod:`.loo`) needs it only for a
    LOO with high Pareto k, then for every such LOO of the law."""
    if cl.logp_batched is None:
        model = cl.spec.model
        q = pt.dmatrix("q")
        replace = raveled_columns(model, q)
        cl.logp_batched = pytensor.function(
            [q], vectorize_graph(model.logp(jacobian=True, sum=True), replace))
    return cl.logp_batched


def prior_scaling_terms(cl: CompiledLaw, posterior, factors) -> np.ndarray:
    """Σ over ``factors`` of ``log π(θ; sd·s) − log π(θ; sd)`` per posterior draw, shape (S,).

    ``factors`` is ``{name: s}`` for names in ``cl.scales``: the
    ``prior_scaling_<name>`` Potentials of the graph evaluated at those
    factors, the log importance weights that take a fit at factor 1 to one at
    ``s`` (:mod:`.reweight`); compiled with the log-likelihood
    (:func:`_loglik_function`). The shared factors are 1 again afterwards.
    """
    names = [n for n in cl.scales if n in factors]
    u = unconstrained_draws(cl, posterior)
    try:
        for name in names:
            cl.scales[name].set_value(float(factors[name]))
        values = cl.prior_scaling(np.ascontiguousarray(u.reshape(-1, u.shape[-1])))
    finally:
        for name in names:
            cl.scales[name].set_value(1.0)
    picked = [v for n, v in zip(cl.scales, values, strict=True) if n in names]
    return np.sum(picked, axis=0) if picked else np.zeros(u.shape[0] * u.shape[1])


def unconstrained_draws(cl: CompiledLaw, posterior) -> np.ndarray:
    """The posterior's draws in the unconstrained space, shape (chain, draw, d) (raveled as
    :func:`janssen.inference.unconstrained.value_layout` lays them out)."""
    post = posterior.to_dataset() if hasattr(posterior, "to_dataset") else posterior
    post = post.transpose(*SAMPLE_DIMS, ...)
    draws = to_unconstrained(cl.forward, {rv: post[rv].values for rv in cl.forward})
    return ravel_draws(draws, value_layout(cl.spec.model),
                       (post.sizes["chain"], post.sizes["draw"]))


def _log_likelihood_group(cl, tree):
    u = unconstrained_draws(cl, tree["posterior"])
    chains, draws = u.shape[:2]
    names, f = cl.loglik
    values = f(np.ascontiguousarray(u.reshape(chains * draws, -1)))
    out = {}
    for name, v in zip(names, values, strict=True):
        dim = f"{name}_dim_0"
        out[name] = xr.DataArray(v.reshape(chains, draws, -1), dims=(*SAMPLE_DIMS, dim),
                                 coords={dim: np.arange(v.shape[1])})
    return xr.Dataset(out)


#: NUTS target acceptance of K_moves: with a free column level its K_dyn is known only
#: through the weak prior and κ/K_dyn, a curved ridge. Measured at 0.8 (PyMC's default):
#: 0 divergences in 9 fits of the bundled files, 6.8 leapfrog steps a draw against 10–12
#: at 0.95, but on the simulation study's data 1–5 divergences in 13 of 40 K_moves fits
#: (cases K_moves and no_gap), 0 at 0.95; so 0.95 stays.
K_MOVES_TARGET_ACCEPT = 0.95


def _nuts_options(cl):
    options = {"fn": cl.fn}
    if cl.law == "K_moves":
        options["target_accept"] = K_MOVES_TARGET_ACCEPT
    return options


def sample_law(cl: CompiledLaw, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
               ci_prob=0.94, prior_scales=None, anchor_decades=None) -> FitResult:
    """Fit the compiled model under the given prior-width factors and K(V) anchor.

    Parameters
    ----------
    cl : CompiledLaw
    engine, draws, tune, chains, seed, ci_prob
        As for :func:`janssen.inference.fitting.fit`.
    prior_scales : dict, optional
        ``{name: factor}`` on the prior sd of names in :data:`SCALABLE`
        (others 1).
    anchor_decades : float, optional
        log10(V_anchor/V_ref) of K_moves (default: the geometric mean of the
        column's velocities, as built).

    Returns
    -------
    FitResult
        With ``timing["settings"]`` recording the factors and the anchor.
    """
    start = time.perf_counter()
    prior_scales = dict(prior_scales or {})
    for name, shared in cl.scales.items():
        shared.set_value(float(prior_scales.get(name, 1.0)))
    if cl.anchor is not None:
        cl.anchor.set_value(cl.anchor_built if anchor_decades is None
                            else float(anchor_decades))
    spec = cl.spec
    with paused_gc():
        try:
            tree, timing = run_engine(spec.model, engine=engine, draws=draws, tune=tune,
                                      chains=chains, seed=seed,
                                      initvals=spec.chain_initvals(chains, seed),
                                      **(_nuts_options(cl) if engine == "nuts" else {}))
        except EngineUnavailable as err:
            raise UsageError(str(err)) from None
        tree["log_likelihood"] = xr.DataTree(_log_likelihood_group(cl, tree))
        summary = summarize(tree, spec.parameters, ci_prob=ci_prob)
        runs = run_summaries(spec, tree, ci_prob)
        # each run's pooled value counts in the diagnostics, as in janssen fit --pool
        diag = diagnostics(tree, {**summary, **{f"{name}[{run}]": s for run, by_name in
                                                runs.items() for name, s in by_name.items()}})
    settings = {"prior_scales": {n: float(s.get_value()) for n, s in cl.scales.items()},
                "k_anchor_decades": None if cl.anchor is None else float(cl.anchor.get_value())}
    adaptation = timing.pop("adaptation", {})  # arrays: the FitResult's, not its timing's
    timing = {"wall_s": time.perf_counter() - start, **timing, "settings": settings}
    return FitResult(spec=spec, tree=tree, summary=summary, diagnostics=diag, engine=engine,
                     ci_prob=ci_prob, timing=timing, inputs=list(cl.inputs), runs=runs,
                     adaptation=adaptation)
