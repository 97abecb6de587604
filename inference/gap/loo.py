"""PSIS-LOO on the joint pointwise log-likelihood, with moment matching for high k.

The observed variables (``obs_column``, ``obs_slider``, ``obs_tripod``,
``obs_static_janssen``) are concatenated, in sorted order, into one variable
``joint`` with one entry per measured row, so that leaving one out means
leaving one measurement out, whatever its file. Rows with a Pareto k above
arviz's ``good_k`` are corrected by moment matching (Paananen et al. 2021,
:func:`arviz.loo_moment_match`) with the model's own log density.
"""

import contextlib
import warnings

import arviz as az
import numpy as np
import pytensor
import pytensor.tensor as pt
import xarray as xr
from pytensor.graph.replace import vectorize_graph
from scipy.special import logsumexp

from ..unconstrained import (
    forward_transforms,
    ravel_draws,
    raveled_columns,
    raveled_labels,
    to_unconstrained,
    value_layout,
)
from .compiled import SAMPLE_DIMS, batched_logp, unconstrained_draws

__all__ = ["joint_log_likelihood", "relative_efficiency", "psis_log_weights", "joint_loo",
           "quiet_psis", "MIN_TAIL_DRAWS", "tail_draws", "fittable_tails"]


#: Fewest tail draws a generalised Pareto fit takes (arviz_stats raises below).
MIN_TAIL_DRAWS = 5


def tail_draws(n_draws, r_eff) -> int:
    """The M largest importance ratios PSIS fits its Pareto tail to (Vehtari et al. 2024,
    §3: M = 3·sqrt(S/r_eff), or S/5 where S·r_eff ≤ 225; arviz_stats' rule)."""
    if n_draws * r_eff > 225:
        return int(np.floor(3 * (n_draws / r_eff) ** 0.5))
    return int(np.floor(n_draws / 5))


def fittable_tails(ll, r_eff):
    """Which observations' tails PSIS can fit: at least :data:`MIN_TAIL_DRAWS` tail
    draws, not all equal. ``ll`` (draws, observations); the tail is the M largest of
    ``−ll`` (the log ratios). arviz_stats raises a ``ValueError`` on the others ("All
    tail values are the same", "n_draws_tail must be at least 5"); deciding from the
    draws, rather than from its messages, keeps a changed message from being taken
    for a broken fit (or the reverse)."""
    m = tail_draws(ll.shape[0], r_eff)
    if m < MIN_TAIL_DRAWS:
        return np.zeros(ll.shape[1], bool)
    tail = -np.sort(ll, axis=0)[:m]  # the m smallest log-likelihoods: the largest ratios
    return np.ptp(tail, axis=0) >= np.finfo(float).tiny


def relative_efficiency(tree) -> float:
    """PSIS's relative efficiency r_eff: mean ESS / draws over the posterior's variables.

    arviz's own rule (one chain: 1), but blind to variables whose ESS is not
    defined (a variable constant over the draws gives NaN, which would make
    r_eff NaN); 1 when none is defined.
    """
    post = tree["posterior"].to_dataset()
    n = post.sizes["chain"] * post.sizes["draw"]
    if post.sizes["chain"] == 1:
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ess = post.azstats.ess(method="mean")
        values = np.hstack([np.ravel(ess[v].values) for v in ess.data_vars]) / n
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else 1.0


def _unsmoothed(ll, draws_distinct):
    """Normalised raw log weights ``−ll − logsumexp(−ll)`` of one observation, and k̂.

    k̂ = −inf where ``ll`` is the same in every draw of a posterior that does
    move (the observation depends on no sampled parameter: the weights are
    uniform and IS-LOO is exact, elpd_i = ll_i); +inf otherwise (a tail of
    repeated values or too few draws: nothing to fit a Pareto tail to).
    """
    lw = -ll - logsumexp(-ll)
    exact = draws_distinct and np.ptp(ll) == 0
    return lw, -np.inf if exact else np.inf


def psis_log_weights(tree, var_name="joint", *, r_eff=None):
    """Pareto-smoothed log weights and k̂ per observation, where a tail can be fitted.

    PSIS (Vehtari et al. 2024) fits a generalised Pareto distribution to the
    largest M importance ratios r_s = 1/p(y_i | θ_s) of an observation
    (M ≈ 3·sqrt(S/r_eff) of S draws) and replaces them by its quantiles; k̂ is
    its shape. arviz raises instead when those M ratios are all equal or M < 5.
    A constant tail means that the M draws with the smallest likelihood of y_i
    give it the *same* value: for a continuous posterior, the draws repeat (a
    chain stuck at one point: NUTS returns its start when every trajectory
    diverges; seeds 1160 and 1170 of the study's K_moves case: the shared fit
    with one of its two chains at one point for all 500 draws), or y_i's
    likelihood depends on no sampled parameter. Smoothing has then nothing to
    do (the quantiles of a point mass are that point) and the weights are the
    raw ratios, normalised. k̂, though, cannot be estimated from a tail with no
    spread; it is +inf, the convention of R's ``loo`` and of arviz's moment
    matching for this case, so that the row counts as unreliable (above
    ``good_k``) and the report says so, since its draws are not a sample of
    the posterior to trust. Where arviz's fit of such a tail returns k̂ = NaN
    (many repeated values but not all; it leaves the weights unsmoothed) k̂
    is +inf too: a NaN would pass every ``k > good_k`` test. The one exception
    is an observation whose log-likelihood is the same in *every* draw of a
    posterior that moves: the ratios are constant, the weights uniform and
    IS-LOO exact (elpd_i = ll_i), k̂ = −inf (a tail with no heaviness at all).
    Fewer than 5 tail draws (S < 25): raw weights, k̂ = +inf.

    Parameters
    ----------
    tree : DataTree
        With ``posterior`` and ``log_likelihood[var_name]`` of dims
        (chain, draw, observation).
    var_name : str
    r_eff : float, optional
        Default :func:`relative_efficiency` of ``tree``.

    Returns
    -------
    log_weights : DataArray
        Normalised log weights, dims (observation, chain, draw), as arviz's.
    pareto_k : DataArray
        dims (observation,).
    degenerate : int
        Observations whose tail could not be fitted (raw weights; k̂ = ±inf).
    """
    ll = tree["log_likelihood"][var_name].transpose(*SAMPLE_DIMS, "observation")
    r_eff = relative_efficiency(tree) if r_eff is None else r_eff
    values = np.asarray(ll.values, float)
    if not fittable_tails(values.reshape(-1, values.shape[-1]), r_eff).all():
        return _per_observation(tree, ll, r_eff)
    log_weights, pareto_k = ll.azstats.psislw(r_eff=r_eff, dim=list(SAMPLE_DIMS))
    return (log_weights, *_unestimated_as_inf(pareto_k))


def _unestimated_as_inf(pareto_k):
    """k̂ = NaN (arviz's fit of a tail with many repeated values) as +inf; and how many.

    Where the shape estimate is NaN arviz leaves the weights unsmoothed; a NaN
    k̂ would pass every ``k > good_k`` test and count the row as reliable."""
    k = np.asarray(pareto_k.values, float).copy()
    nan = np.isnan(k)
    k[nan] = np.inf
    return pareto_k.copy(data=k), int(nan.sum())


def _per_observation(tree, ll, r_eff):
    """:func:`psis_log_weights` one observation at a time (a tail arviz cannot fit)."""
    post = tree["posterior"].to_dataset()
    draws_distinct = any(np.ptp(np.asarray(post[v], float).reshape(-1)) > 0
                         for v in post.data_vars)
    values = np.asarray(ll.values, float)
    fittable = fittable_tails(values.reshape(-1, values.shape[-1]), r_eff)
    lw, k, degenerate = np.empty(values.shape), np.empty(values.shape[-1]), 0
    for i in range(values.shape[-1]):
        if fittable[i]:
            w, ki = ll.isel(observation=[i]).azstats.psislw(r_eff=r_eff, dim=list(SAMPLE_DIMS))
            lw[..., i] = w.transpose(*SAMPLE_DIMS, "observation").values[..., 0]
            k[i] = float(ki.values[0])
            if np.isnan(k[i]):
                k[i], degenerate = np.inf, degenerate + 1
        else:
            w, k[i] = _unsmoothed(values[..., i].reshape(-1), draws_distinct)
            lw[..., i] = w.reshape(values.shape[:-1])
            degenerate += 1
    dims = (*SAMPLE_DIMS, "observation")
    log_weights = xr.DataArray(lw, dims=dims, coords=ll.coords).transpose("observation",
                                                                          *SAMPLE_DIMS)
    pareto_k = xr.DataArray(k, dims=("observation",),
                            coords={c: v for c, v in ll.coords.items()
                                    if v.dims == ("observation",)})
    return log_weights, pareto_k, degenerate


def joint_log_likelihood(tree):
    """A DataTree whose ``log_likelihood`` holds one variable ``joint``.

    The observed variables of ``tree["log_likelihood"]`` are concatenated in
    sorted name order along a new dimension ``observation`` (one entry per
    measured row); the posterior is carried along (for the relative
    efficiency of PSIS).
    """
    ll = tree["log_likelihood"].to_dataset()
    parts = []
    for name in sorted(ll.data_vars):
        da = ll[name]
        (obs_dim,) = [d for d in da.dims if d not in SAMPLE_DIMS]
        parts.append(da.rename({obs_dim: "observation"}).drop_vars("observation"))
    joint = xr.concat(parts, dim="observation").transpose(*SAMPLE_DIMS, "observation")
    return xr.DataTree.from_dict({"posterior": tree["posterior"].to_dataset(),
                                  "log_likelihood": xr.Dataset({"joint": joint})})


def _built_functions(spec, tree, names):
    """Unconstrained draws, batched log density and concatenated log-likelihood of a
    fit without a compiled law (compiled here, for this one LOO).

    Built by hand rather than by ``arviz``'s PyMC helper, which refuses
    models with a ``pm.Potential``: here the Potentials are prior terms (the
    K·µ reparameterisation) and belong in the log density, which
    ``model.logp()`` includes.
    """
    model = spec.model
    post = tree["posterior"].to_dataset().transpose(*SAMPLE_DIMS, ...)
    forward = forward_transforms(model, batch_ndim=len(SAMPLE_DIMS))
    draws = to_unconstrained(forward, {rv: post[rv].values for rv in forward})
    u = ravel_draws(draws, value_layout(model), (post.sizes["chain"], post.sizes["draw"]))
    q = pt.dmatrix("q")
    replace = raveled_columns(model, q)
    logp = vectorize_graph(model.logp(jacobian=True, sum=True), replace)
    terms = vectorize_graph(model.logp(vars=[model[n] for n in names], sum=False), replace)
    loglik = pt.concatenate([t.reshape((q.shape[0], -1)) for t in terms], axis=1)
    return u, pytensor.function([q], logp), pytensor.function([q], loglik)


def _compiled_functions(cl, tree):
    """The same three from a compiled law: nothing compiled but, once per law, the
    batched log density (:func:`.compiled.batched_logp`)."""
    _, f = cl.loglik  # sorted observed names, the order of joint_log_likelihood

    def loglik(x):
        return np.concatenate(f(x), axis=1)

    return unconstrained_draws(cl, tree["posterior"]), batched_logp(cl), loglik


def _moment_match_functions(u, f_logp, f_loglik, value_names):
    """``upars`` and the two callables :func:`arviz.loo_moment_match` takes."""
    upars = xr.DataArray(u, dims=(*SAMPLE_DIMS, "upar"), coords={"upar": list(value_names)})

    def flat(u):
        u = u.transpose(*SAMPLE_DIMS, ...)
        return u, np.ascontiguousarray(u.values.reshape(-1, u.shape[-1]))

    def log_prob(u):
        u, x = flat(u)
        return xr.DataArray(f_logp(x).reshape(u.shape[:2]), dims=SAMPLE_DIMS)

    def log_lik_i(u, i):
        u, x = flat(u)
        return xr.DataArray(f_loglik(x)[:, int(i)].reshape(u.shape[:2]), dims=SAMPLE_DIMS)

    return upars, log_prob, log_lik_i


@contextlib.contextmanager
def quiet_psis():
    """ArviZ's warnings about high Pareto k (and moment matching's about what it could not
    fix) kept off stderr: the counts, the largest k and the refits they lead to are
    reported with the results (the LOO table, the sensitivity table's ``how``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        warnings.filterwarnings("ignore", message="overflow encountered in exp")
        yield


def joint_loo(result, *, moment_match=True, compiled=None):
    """PSIS-LOO of a fit on its joint pointwise log-likelihood.

    Parameters
    ----------
    result : FitResult
    moment_match : bool
        Correct rows whose Pareto k exceeds ``good_k`` by moment matching.
    compiled : CompiledLaw, optional
        The law ``result`` was sampled with (:func:`.compiled.sample_law`):
        moment matching then uses its compiled functions instead of
        compiling its own.

    Returns
    -------
    elpd : arviz ELPDData
        With pointwise ``elpd_i`` and ``pareto_k``.
    info : dict
        elpd_loo, se, p_loo, max_pareto_k, max_pareto_k_psis, n_high_k,
        good_k, moment_matched, and ``moment_match_error`` if it failed.
    """
    tree = joint_log_likelihood(result.tree)
    with quiet_psis():
        log_weights, pareto_k, degenerate = psis_log_weights(tree)
        elpd = az.loo(tree, pointwise=True, var_name="joint", reff=relative_efficiency(tree),
                      log_weights=log_weights, pareto_k=pareto_k)
        k_psis = np.asarray(elpd.pareto_k)
        info = {"max_pareto_k_psis": float(k_psis.max()), "moment_matched": 0,
                "degenerate_tails": degenerate}
        high = int((k_psis > elpd.good_k).sum())
        if moment_match and high:
            names = sorted(result.tree["log_likelihood"].data_vars)
            try:
                functions = (_built_functions(result.spec, result.tree, names)
                             if compiled is None else _compiled_functions(compiled, result.tree))
                upars, log_prob, log_lik_i = _moment_match_functions(
                    *functions, raveled_labels(value_layout(result.spec.model)))
                elpd = az.loo_moment_match(tree, elpd, log_prob_upars_fn=log_prob,
                                           log_lik_i_upars_fn=log_lik_i, upars=upars,
                                           var_name="joint", pointwise=True)
                info["moment_matched"] = high
            except Exception as err:  # keep the PSIS estimate, say why
                info["moment_match_error"] = f"{type(err).__name__}: {err}"
    k = np.asarray(elpd.pareto_k)
    info.update(elpd_loo=float(elpd.elpd), se=float(elpd.se), p_loo=float(elpd.p),
                max_pareto_k=float(k.max()), n_high_k=int((k > elpd.good_k).sum()),
                good_k=float(elpd.good_k), n_observations=int(k.size))
    return elpd, info
