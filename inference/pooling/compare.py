"""``janssen fit FILE... --pool NAME --compare``: complete, partial or no pooling?

Three models of the same files: *complete* pooling (every parameter shared, the fit
without ``--pool``), *partial* pooling (``--pool``: the runs' values from a fitted
population) and *no* pooling (each run's value on the parameter's own prior, no
population). Two questions, two estimates:

- **a new row of a run already seen**: PSIS-LOO on the joint pointwise log-likelihood
  (:func:`..gap.loo.joint_loo`, the gap's, with its moment matching), elpd and se per
  model, stacking weights (Yao et al. 2018, :func:`arviz.compare`) and the difference of
  each to the best with its pointwise se;
- **a new run**: leave-one-*run*-out, by K-fold over the runs (Vehtari, Gelman & Gabry
  2017, §4: K-fold where the left-out unit is a group). Each run in turn is left out,
  the three models fitted to the others, and the left-out run's rows scored jointly by
  ``log (1/S) Σ_s p(y_run | θ_s, θ_new,s)``: partial pooling draws the new run's value
  from the population (``θ_new,s`` from ``NAME_pop_mean``, ``NAME_pop_sd`` of draw
  ``s``), complete pooling uses the shared value, no pooling has nothing but the
  parameter's prior. Cost: 3 × (runs) fits; done where that is at most
  :data:`MAX_LORO_FITS` fits and every left-out row has a Normal likelihood that
  :func:`..adequacy.block_predictions` predicts (column, slider, tripod, static Janssen:
  the stick-slip likelihoods carry Jacobians and steady rows it does not score);
  otherwise skipped, with the reason.

The model that predicts a new run best is the one with the largest leave-one-run-out
elpd, told apart from the next by the gap's rule (:func:`..gap.compare.distinct`: more
than 2 se of the difference, and at least 4); where leave-one-run-out was skipped, the
answer rests on PSIS-LOO and says so.
"""

import dataclasses
import math

import numpy as np
from scipy.special import logsumexp

__all__ = ["MODELS", "MAX_LORO_FITS", "compare_pooling", "format_compare", "leave_run_out"]

#: The three models, in the order reported.
MODELS = ("complete", "partial", "none")

#: Most fits leave-one-run-out runs (3 models × runs): beyond, it is not cheap.
MAX_LORO_FITS = 30

#: Posterior draws each left-out run is scored with (evenly thinned).
LORO_DRAWS = 1000

#: Observed variables whose rows leave-one-run-out can score (Normal likelihoods).
_SCORABLE = ("obs_column", "obs_slider", "obs_tripod", "obs_static_janssen")


def _loo(results):
    """``(elpds, infos)`` of each model's PSIS-LOO, with stacking weights."""
    # arviz (+2.9 s over NumPy, see .summary) only when --compare runs
    import arviz as az

    from ..gap.loo import joint_loo

    elpds, infos = {}, {}
    for model, result in results.items():
        elpds[model], info = joint_loo(result)
        infos[model] = {k: info[k] for k in ("elpd_loo", "se", "p_loo", "max_pareto_k",
                                             "n_high_k")}
    table = az.compare(elpds, method="stacking", round_to="none")
    for model in elpds:
        infos[model]["weight"] = float(table.loc[model, "weight"])
    return elpds, infos


def _differences(pointwise, best):
    """Each model's elpd minus the best's, with the pointwise se (the gap's rule)."""
    # the gap's elpd difference and separation rule, reused
    from ..gap.compare import distinct

    out = {}
    for model, values in pointwise.items():
        d = np.asarray(values, float) - np.asarray(pointwise[best], float)
        diff = {"elpd_diff": float(d.sum()), "se": float(math.sqrt(d.size * d.var()))}
        out[model] = {**diff, "distinct": bool(distinct(diff)) if model != best else False}
    return out


def _split_run(datasets, label):
    """``(held_out, rest)`` datasets: the rows of run ``label`` and the others."""
    # the model's run labels (NumPy only)
    from janssen.models.pooling import run_labels

    held, rest = [], []
    for ds in datasets:
        mine = run_labels(ds) == label
        for keep, into in ((mine, held), (~mine, rest)):
            if keep.all():
                into.append(ds)
            elif keep.any():
                into.append(dataclasses.replace(ds, frame=ds.frame[keep].reset_index(drop=True),
                                                rows=ds.rows[keep]))
    return held, rest


def _new_run_draws(result, names, model, rng):
    """``{name: draws}`` of a new run's value of each pooled name under ``model``:
    the population's draw (partial), the shared value (complete), the prior (none)."""
    # the priors' draws (NumPy) and the model's priors
    from janssen.models.priors import prior_for

    post = result.tree["posterior"]
    out = {}
    for name in names:
        if model == "complete":
            continue
        n = int(np.prod(post[f"{name}_pop_sd" if model == "partial" else name].shape[:2]))
        prior = prior_for(name, result.spec.priors)
        if model == "partial":
            m = np.asarray(post[f"{name}_pop_mean"], float).reshape(-1)
            s = np.asarray(post[f"{name}_pop_sd"], float).reshape(-1)
            z = rng.standard_normal(n)
            out[name] = np.exp(np.log(m) + s * z) if prior.positive else m + s * z
        else:
            out[name] = _prior_draws(prior, n, rng)
    return out


def _prior_draws(prior, n, rng):
    """``n`` draws of ``prior`` (PyMC's own sampler of the distribution)."""
    # PyMC: a fit has run already
    import pymc as pm

    return np.asarray(pm.draw(prior.pymc_dist(), draws=n, random_seed=rng), float)


def _score_run(train, held_out, names, model, rng, constants):
    """``log (1/S) Σ_s p(y_run | θ_s)`` of the left-out run's rows (module docstring)."""
    # the predictive locations and scales, and the model's builder
    import xarray as xr
    from janssen.models.scenes import build_model
    from scipy.stats import norm

    from ..adequacy import block_predictions

    spec = build_model(held_out, constants=constants, fixed=train.spec.fixed)
    post = train.tree["posterior"]
    chains, draws = post.sizes["chain"], post.sizes["draw"]
    values = {v: np.asarray(post[v], float) for v in post.data_vars if post[v].ndim == 2}
    for name, new in _new_run_draws(train, names, model, rng).items():
        values[name] = new.reshape(chains, draws)
    posterior = xr.Dataset({k: (("chain", "draw"), v) for k, v in values.items()})
    blocks = block_predictions(spec, posterior, max_draws=LORO_DRAWS)
    total = 0.0
    for name, block in blocks.items():
        if "error" in block or name not in _SCORABLE:
            raise ValueError(f"{name}: {block.get('error', 'not scored')}")
        total = total + norm.logpdf(block["y"], block["loc"], block["scale"]).sum(axis=1)
    return float(logsumexp(total) - math.log(np.size(total)))


def leave_run_out(datasets, names, labels, fit_run, constants):
    """Leave-one-run-out elpd of each model: ``{model: [elpd per run]}``, or a reason
    (str) why it was not run."""
    kinds = {ds.kind for ds in datasets}
    if not kinds <= {"column", "slider", "tripod", "static_janssen"}:
        return ("stick-slip rows: their likelihood carries Jacobians and steady rows that "
                "the new-run score does not hold")
    if len(labels) < 3:
        return (f"{len(labels)} runs: leaving one out leaves one, which no population "
                "can be fitted to")
    if len(MODELS) * len(labels) > MAX_LORO_FITS:
        return f"{len(labels)} runs: {len(MODELS) * len(labels)} fits (over {MAX_LORO_FITS})"
    rng = np.random.default_rng(0x1080)
    out = {m: [] for m in MODELS}
    for label in labels:
        held_out, rest = _split_run(datasets, label)
        for model in MODELS:
            pooled = names if model != "complete" else ()
            train = fit_run(rest, pool=tuple(pooled), mode=model)
            out[model].append(_score_run(train, held_out, names, model, rng, constants))
    return out


def compare_pooling(datasets, names, partial, fit_run, constants) -> dict:
    """PSIS-LOO and leave-one-run-out of complete, partial and no pooling.

    Parameters
    ----------
    datasets : list of Dataset
    names : tuple of str
        The pooled parameters.
    partial : FitResult
        The partial-pooling fit (with its log-likelihood group).
    fit_run : callable
        ``fit_run(datasets, pool=..., mode="complete" | "partial" | "none")`` → FitResult
        with the command's budget and seed, and a log-likelihood group.
    constants : Constants

    Returns
    -------
    dict
        ``loo``: ``{model: elpd_loo, se, p_loo, max_pareto_k, n_high_k, weight,
        elpd_diff, dse}``; ``leave_one_run_out``: ``{model: {elpd, se, per_run}}`` and
        its differences, or ``{"skipped": reason}``; ``new_run_best``; ``verdict``.
    """
    results = {"complete": fit_run(datasets, pool=(), mode="complete"), "partial": partial,
               "none": fit_run(datasets, pool=names, mode="none")}
    elpds, infos = _loo(results)
    best_loo = max(infos, key=lambda m: infos[m]["elpd_loo"])
    loo_diffs = _differences({m: e.elpd_i for m, e in elpds.items()}, best_loo)
    for model, diff in loo_diffs.items():
        infos[model].update(elpd_diff=diff["elpd_diff"], dse=diff["se"])
    loo_close = [m for m in MODELS if m != best_loo and not loo_diffs[m]["distinct"]]
    seen = (f"a new row of a seen run: {best_loo} pooling (PSIS-LOO)"
            + (f", not told apart from {' and '.join(loo_close)}" if loo_close else ""))
    labels = partial.spec.pool.run_labels(names[0])
    loro = leave_run_out(datasets, names, labels, fit_run, constants)
    if isinstance(loro, str):
        verdict = f"{seen}; a new run: not estimated (leave-one-run-out skipped: {loro})"
        return {"loo": infos, "leave_one_run_out": {"skipped": loro},
                "new_run_best": None, "verdict": verdict}
    best = max(loro, key=lambda m: sum(loro[m]))
    diffs = _differences(loro, best)
    table = {m: {"elpd": float(sum(v)), "se": float(math.sqrt(len(v) * np.var(v))),
                 "per_run": dict(zip(labels, map(float, v), strict=True)),
                 "elpd_diff": diffs[m]["elpd_diff"], "dse": diffs[m]["se"]}
             for m, v in loro.items()}
    close = [m for m in MODELS if m != best and not diffs[m]["distinct"]]
    verdict = (f"a new run: {best} pooling predicts best (leave-one-run-out)"
               + (f", not told apart from {' and '.join(close)}" if close else "")
               + f"; {seen}")
    return {"loo": infos, "leave_one_run_out": table, "new_run_best": best,
            "verdict": verdict}


def format_compare(result) -> str:
    """The ``--compare`` lines."""
    lines = ["pooling compared (PSIS-LOO, a new row of a seen run):",
             f"  {'model':<10}{'elpd_loo':>10}{'se':>8}{'p_loo':>8}{'Δelpd':>9}{'dse':>7}"
             f"{'weight':>8}{'max k':>7}"]
    for m in MODELS:
        i = result["loo"][m]
        lines.append(f"  {m:<10}{i['elpd_loo']:>10.1f}{i['se']:>8.1f}{i['p_loo']:>8.1f}"
                     f"{i['elpd_diff']:>9.1f}{i['dse']:>7.1f}{i['weight']:>8.2f}"
                     f"{i['max_pareto_k']:>7.2f}")
    loro = result["leave_one_run_out"]
    if "skipped" in loro:
        lines.append(f"leave-one-run-out: skipped ({loro['skipped']})")
    else:
        lines.append("leave-one-run-out (K-fold over runs, a new run):")
        lines.append(f"  {'model':<10}{'elpd':>10}{'se':>8}{'Δelpd':>9}{'dse':>7}")
        for m in MODELS:
            i = loro[m]
            lines.append(f"  {m:<10}{i['elpd']:>10.1f}{i['se']:>8.1f}{i['elpd_diff']:>9.1f}"
                         f"{i['dse']:>7.1f}")
    lines.append(result["verdict"])
    return "\n".join(lines)
