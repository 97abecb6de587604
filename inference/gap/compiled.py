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
  log10(V_anchor/V_ref) (:func:`janssen.models.scenes.k_anchor_velocity`).

:func:`sample_law` sets those values, samples with the compiled function and
adds the ``log_likelihood`` group; it returns a
:class:`janssen.inference.fitting.FitResult` without the posterior
predictive and adequacy groups that ``janssen fit`` adds (the gap reads
neither).
"""

import time
from dataclasses import dataclass, field

import numpy as np
import pytensor
import pytensor.tensor as pt
import xarray as xr
from pytensor.graph.replace import vectorize_graph

from ..engines import EngineUnavailable, paused_gc, run_engine
from ..errors import UsageError
from ..fitting import FitResult
from ..summary import diagnostics, summarize
from ..unconstrained import forward_transforms, logp_dlogp, to_unconstrained

__all__ = ["SCALABLE", "CompiledLaw", "compile_law", "sample_law", "unconstrained_draws"]


#: Parameters whose prior width the sensitivity analysis scales (shared factors).
SCALABLE = ("K", "K_dyn", "kappa")

_SAMPLE_DIMS = ("chain", "draw")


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

    @property
    def anchor(self):
        """The shared ``k_anchor_decades`` (K_moves), or None."""
        return self.spec.shared.get("k_anchor_decades")


def _prior_scale_terms(spec):
    """Add ``log π(θ; s·sd) − log π(θ; sd)`` for each scalable prior; return the factors."""
    import pymc as pm
    from janssen.models.priors import Prior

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


def _loglik_function(model):
    """Batched pointwise log-likelihood: unconstrained draws (n, d) → [(n, rows)] per variable."""
    value_vars = list(model.value_vars)
    q = pt.dmatrix("q")
    replace = {v: q[:, i] for i, v in enumerate(value_vars)}
    names = sorted(rv.name for rv in model.observed_RVs)
    terms = model.logp(vars=[model[n] for n in names], sum=False)
    terms = [vectorize_graph(t, replace).reshape((q.shape[0], -1)) for t in terms]
    f = pytensor.function([q], terms)
    return names, f


def compile_law(datasets, law, *, priors, fixed, constants) -> CompiledLaw:
    """Build the model of ``law`` once and compile what its fits need."""
    from janssen.models.scenes import build_model

    start = time.perf_counter()
    with paused_gc():
        try:
            spec = build_model(datasets, priors=dict(priors), fixed=dict(fixed),
                               constants=constants, column_law=law)
        except ValueError as err:
            raise UsageError(str(err)) from None
        scales = _prior_scale_terms(spec)
        fn = logp_dlogp(spec.model)
        loglik = _loglik_function(spec.model)
        forward = forward_transforms(spec.model, batch_ndim=len(_SAMPLE_DIMS))
    anchor = spec.shared.get("k_anchor_decades")
    return CompiledLaw(law=law, spec=spec, fn=fn, loglik=loglik, forward=forward,
                       value_names=[v.name for v in spec.model.value_vars], scales=scales,
                       inputs=[str(ds.path) for ds in datasets],
                       compile_s=time.perf_counter() - start,
                       anchor_built=None if anchor is None else float(anchor.get_value()))


def unconstrained_draws(cl: CompiledLaw, posterior) -> np.ndarray:
    """The posterior's draws in the unconstrained space, shape (chain, draw, d)."""
    post = posterior.to_dataset() if hasattr(posterior, "to_dataset") else posterior
    post = post.transpose(*_SAMPLE_DIMS, ...)
    draws = to_unconstrained(cl.forward, {rv: post[rv].values for rv in cl.forward})
    return np.stack([np.asarray(draws[n], float) for n in cl.value_names], axis=-1)


def _log_likelihood_group(cl, tree):
    u = unconstrained_draws(cl, tree["posterior"])
    chains, draws = u.shape[:2]
    names, f = cl.loglik
    values = f(np.ascontiguousarray(u.reshape(chains * draws, -1)))
    out = {}
    for name, v in zip(names, values, strict=True):
        dim = f"{name}_dim_0"
        out[name] = xr.DataArray(v.reshape(chains, draws, -1), dims=(*_SAMPLE_DIMS, dim),
                                 coords={dim: np.arange(v.shape[1])})
    return xr.Dataset(out)


#: NUTS target acceptance of K_moves: with a free column level its K_dyn is known only
#: through the weak prior and κ/K_dyn, a curved ridge on which 0.8 left divergences.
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
        diag = diagnostics(tree, summary)
    settings = {"prior_scales": {n: float(s.get_value()) for n, s in cl.scales.items()},
                "k_anchor_decades": None if cl.anchor is None else float(cl.anchor.get_value())}
    timing = {"wall_s": time.perf_counter() - start, **timing, "settings": settings}
    return FitResult(spec=spec, tree=tree, summary=summary, diagnostics=diag, engine=engine,
                     ci_prob=ci_prob, timing=timing, inputs=list(cl.inputs))
