"""Each run's summary of a pooled fit, the per-run table and ``janssen check --pool``.

A pooled parameter ``NAME`` is a vector over its runs in the posterior; ``runs`` holds
the summary (mean, sd, ci_low, ci_high, ess_bulk, r_hat, as every other parameter's) of
each run's value, keyed by the run's label (a file path, or a ``run`` value), and the
population is ``NAME_pop_mean`` (the population median for a positive parameter) and
``NAME_pop_sd`` (the sd of ``log NAME`` for a positive one, a relative spread; of
``NAME`` itself for a signed one) among the parameters.
"""

import numpy as np
from janssen.models.constants import PAPER
from janssen.models.model_builder import frames_by_kind
from janssen.models.pooling import (
    CENTRED_MIN_ROWS,
    CENTRING_BY_DATA,
    PARAMETER_KINDS,
    centred_where_pinned,
    plan_pooling,
)
from janssen.models.priors import pop_sd_prior, prior_for
from janssen.models.scenes import PRODUCTS, held_parameters

from ..errors import UsageError
from ..summary import format_table, summarize

__all__ = ["run_summaries", "pooled_json", "format_runs", "pool_check", "format_pool_check",
           "pool_plan"]


def _run_draws(tree, plan, name):
    """``{label: (chain, draw) array}`` of the run values of ``name``."""
    draws = np.asarray(tree["posterior"][name], float)
    return {label: draws[..., i] for i, label in enumerate(plan.run_labels(name))}


def run_summaries(spec, tree, ci_prob) -> dict:
    """``{run label: {NAME: summary}}`` of every pooled parameter (DESIGN.md §8 ``runs``)."""
    plan, out = spec.pool, {}
    if plan is None:
        return out
    for name in plan.names:
        if name not in tree["posterior"]:
            continue  # fixed
        runs = _run_draws(tree, plan, name)
        summary = summarize({"posterior": runs}, list(runs), ci_prob=ci_prob)
        for label, s in summary.items():
            out.setdefault(label, {})[name] = s
    return out


def _scale(spec, name) -> str:
    return "log" if prior_for(name, spec.priors).positive else "linear"


def pooled_json(spec) -> dict:
    """``{NAME: {"runs", "scale", "centred", "pop_sd_prior"}}``: how each parameter was
    pooled (the JSON's ``pooling``)."""
    plan = spec.pool
    return {name: {"runs": plan.run_labels(name), "scale": _scale(spec, name),
                   "centred": [bool(c) for c in plan.centred[name]],
                   "pop_sd_prior": str(spec.priors.get(f"{name}_pop_sd", ""))}
            for name in plan.names if f"{name}_pop_sd" in spec.priors} if plan else {}


def format_runs(spec, summary, runs, ci_prob) -> str:
    """Per pooled parameter: the population line, then one row per run."""
    plan = spec.pool
    if plan is None:
        return ""
    blocks = []
    for name in plan.names:
        if name not in next(iter(runs.values()), {}):
            continue
        mean, sd = summary.get(f"{name}_pop_mean"), summary.get(f"{name}_pop_sd")
        pct = f"{100 * ci_prob:g}%"
        if mean and sd:
            log = _scale(spec, name) == "log"
            spread = "sd of log, a relative spread" if log else "sd, in its units"
            head = (f"{name} by run: population {'median' if log else 'mean'} "
                    f"{mean['mean']:.4g} [{mean['ci_low']:.4g}, {mean['ci_high']:.4g}], "
                    f"run-to-run spread {sd['mean']:.3g} [{sd['ci_low']:.3g}, "
                    f"{sd['ci_high']:.3g}] ({spread}; {pct} intervals)")
        else:
            head = f"{name} by run: no pooling (each run on its own prior)"
        table = {label: runs[label][name] for label in plan.run_labels(name)}
        # the first column names runs here (same width as "parameter")
        blocks.append(head + "\n" + format_table(table, ci_prob).replace("parameter",
                                                                         "run      ", 1))
    return "\n".join(blocks)


def pool_plan(datasets, names, fixed=(), constants=PAPER):
    """The run plan a fit of ``datasets`` pooling ``names`` would use
    (:func:`janssen.models.pooling.plan_pooling`, the levels centred as
    :func:`~janssen.models.pooling.centred_where_pinned` decides); a refusal as a
    one-line :class:`UsageError` (exit 2)."""
    try:
        held = held_parameters(datasets)
        plan = plan_pooling(datasets, names, held, fixed=fixed, products=tuple(PRODUCTS))
    except ValueError as err:
        raise UsageError(str(err)) from None
    return plan and centred_where_pinned(plan, frames_by_kind(datasets), constants)


def pool_check(datasets, names, fixed=(), constants=PAPER, priors=None) -> list:
    """What ``janssen check --pool`` lists: per name, its runs, their rows, centred or
    not, and the population-sd prior with why (``priors``: ``--prior NAME_pop_sd``
    overrides)."""
    plan = pool_plan(datasets, names, fixed, constants)
    if plan is None:
        return []
    out = []
    for name in plan.names:
        kinds = [k for k in PARAMETER_KINDS[name] if k in plan.rows]
        counts = np.zeros(len(plan.labels), dtype=int)
        for k in kinds:
            counts += np.bincount(plan.rows[k], minlength=len(plan.labels))
        prior, why = pop_sd_prior(name)
        if f"{name}_pop_sd" in (priors or {}):
            prior, why = priors[f"{name}_pop_sd"], "set by --prior"
        out.append({"name": name, "n_runs": len(plan.runs_of[name]),
                    "runs": [{"run": plan.labels[r], "rows": int(counts[r]),
                              "centred": bool(c)}
                             for r, c in zip(plan.runs_of[name], plan.centred[name],
                                             strict=True)],
                    "scale": "log" if prior_for(name).positive else "linear",
                    "pop_sd_prior": str(prior), "why": why})
    return out


def format_pool_check(entries) -> str:
    """The ``check --pool`` lines."""
    lines = []
    for e in entries:
        lines.append(f"pooled: {e['name']} over {e['n_runs']} runs ({e['scale']} scale), "
                     f"{e['name']}_pop_sd ~ {e['pop_sd_prior']}: {e['why']}")
        for r in e["runs"]:
            why = ("its rows pin it less tightly than the runs spread"
                   if e["name"] in CENTRING_BY_DATA else f"under {CENTRED_MIN_ROWS} rows")
            how = "centred" if r["centred"] else f"non-centred ({why})"
            lines.append(f"  {r['run']}: {r['rows']} rows, {how}")
    return "\n".join(lines)
