"""PSIS-LOO on the joint pointwise log-likelihood, with moment matching for high k.

The observed variables (``obs_column``, ``obs_slider``, ``obs_tripod``,
``obs_static_janssen``) are concatenated, in sorted order, into one variable
``joint`` with one entry per measured row, so that leaving one out means
leaving one measurement out, whatever its file. Rows with a Pareto k above
arviz's ``good_k`` are corrected by moment matching (Paananen et al. 2021,
:func:`arviz.loo_moment_match`) with the model's own log density.
"""

import warnings

import arviz as az
import numpy as np
import pytensor
import pytensor.tensor as pt
import xarray as xr
from pytensor.graph.replace import vectorize_graph

from ..unconstrained import forward_transforms, to_unconstrained
from .compiled import batched_logp, unconstrained_draws

__all__ = ["joint_log_likelihood", "joint_loo"]


_SAMPLE_DIMS = ("chain", "draw")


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
        (obs_dim,) = [d for d in da.dims if d not in _SAMPLE_DIMS]
        parts.append(da.rename({obs_dim: "observation"}).drop_vars("observation"))
    joint = xr.concat(parts, dim="observation").transpose(*_SAMPLE_DIMS, "observation")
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
    value_vars = list(model.value_vars)
    post = tree["posterior"].to_dataset().transpose(*_SAMPLE_DIMS, ...)
    forward = forward_transforms(model, batch_ndim=len(_SAMPLE_DIMS))
    draws = to_unconstrained(forward, {rv: post[rv].values for rv in forward})
    u = np.stack([np.asarray(draws[v.name], dtype=float) for v in value_vars], axis=-1)
    q = pt.dmatrix("q")
    replace = {v: q[:, i] for i, v in enumerate(value_vars)}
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
    upars = xr.DataArray(u, dims=(*_SAMPLE_DIMS, "upar"), coords={"upar": list(value_names)})

    def flat(u):
        u = u.transpose(*_SAMPLE_DIMS, ...)
        return u, np.ascontiguousarray(u.values.reshape(-1, u.shape[-1]))

    def log_prob(u):
        u, x = flat(u)
        return xr.DataArray(f_logp(x).reshape(u.shape[:2]), dims=_SAMPLE_DIMS)

    def log_lik_i(u, i):
        u, x = flat(u)
        return xr.DataArray(f_loglik(x)[:, int(i)].reshape(u.shape[:2]), dims=_SAMPLE_DIMS)

    return upars, log_prob, log_lik_i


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
    with warnings.catch_warnings():
        # arviz warns about high k (and moment matching about what it could not fix)
        # on stderr; the counts and the largest k are reported with the result instead.
        warnings.simplefilter("ignore", UserWarning)
        warnings.filterwarnings("ignore", message="overflow encountered in exp")
        elpd = az.loo(tree, pointwise=True, var_name="joint")
        k_psis = np.asarray(elpd.pareto_k)
        info = {"max_pareto_k_psis": float(k_psis.max()), "moment_matched": 0}
        high = int((k_psis > elpd.good_k).sum())
        if moment_match and high:
            names = sorted(result.tree["log_likelihood"].data_vars)
            try:
                functions = (_built_functions(result.spec, result.tree, names)
                             if compiled is None else _compiled_functions(compiled, result.tree))
                upars, log_prob, log_lik_i = _moment_match_functions(
                    *functions, [v.name for v in result.spec.model.value_vars])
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
