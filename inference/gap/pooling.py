"""``janssen gap --pool NAME``: the run levels the gap's laws pool, the refusals, the report.

The issue's words: "pools levels when asked, so that a gap is not an artefact of one
day's level". Column runs measured on different days (or slider runs) differ in level
by a few per cent; with one level for every run, and runs measured over different
velocity ranges (day 1 slow, day 2 fast), the level offsets leak into the fitted slopes
and so into delta_b = b_slider − b_col. Each of the three laws (:data:`.data.GAP_LAWS`)
pools the named parameters the same way :func:`janssen.models.scenes.build_model` pools
them for ``janssen fit --pool`` (DESIGN.md §8): one value per run, drawn from a
population ``NAME_pop_mean``, ``NAME_pop_sd``.

What may be pooled: the levels ``mu_d_ref`` (column) and ``mu_ref_slider`` (slider),
``mu_s_static``, the noise terms ``sigma_*``. Refused in one line (exit 2, before any
sampling):

- the slopes the gap compares or shares between column and slider (:data:`SHARED_SLOPES`):
  the gap is a statement about slopes common to the runs;
- ``K`` and ``K_dyn``: under shared and mu_differs the column's K is the constant K,
  under K_moves it is K_dyn·(V/V_a)^κ and K is the static one, so "pool K" would pool a
  different quantity in each law;
- what :func:`janssen.models.pooling.plan_pooling` refuses (one run, a name no law
  holds, a fixed one, the column's level beside wall-stress files).

Downstream, a quantity read from one value per draw reads the population
(:func:`.column.parameter_draws`: ``NAME_pop_mean``, the population median of a
positive level), so delta_b, κ, K(V) = p(V)/µ_slider(V) of one wall law, the figures'
fitted curves and the sensitivity analysis are the population's.
"""

from janssen.models.pooling import plan_pooling
from janssen.models.scenes import PRODUCTS

from ..errors import UsageError
from ..pooling.report import format_runs, pooled_json, run_summaries
from .data import GAP_LAWS

__all__ = ["SHARED_SLOPES", "check_pool", "pooling_summary", "format_pooling", "pooling_note"]


#: Slopes the gap compares (b_slider, b_col, κ) or that column and slider share under
#: shared and K_moves (b, the humidity slopes): never pooled in ``janssen gap``.
SHARED_SLOPES = ("b", "b_col", "b_slider", "kappa", "c_rh", "c_rh_slider")


def check_pool(datasets, names, held, fixed) -> tuple:
    """The ``--pool`` names of a gap run, or a one-line :class:`UsageError` (exit 2).

    Parameters
    ----------
    datasets : list of Dataset
    names : tuple of str
    held : dict
        ``{law: [parameter, ...]}`` (:func:`.fits.check_names`).
    fixed : dict
        ``--set`` values (a parameter whose product K·µ is fixed is fixed too).
    """
    names = tuple(names)
    if not names:
        return ()
    every = sorted(set().union(*held.values()))
    fixed_names = {*fixed, *(n for n, product in PRODUCTS.items() if product in fixed)}
    for name in names:
        if name in SHARED_SLOPES:
            raise UsageError(f"--pool {name}: janssen gap compares slopes shared by every "
                             "run (b_slider, b_col, kappa); pool the levels mu_d_ref, "
                             "mu_ref_slider, mu_s_static or the noise terms")
        if name in ("K", "K_dyn"):
            raise UsageError(f"--pool {name}: not in janssen gap (the column's K is K under "
                             "shared and mu_differs but K_dyn·(V/V_a)^kappa under K_moves, "
                             "so each law would pool another quantity); pool mu_d_ref")
        if name not in every:
            raise UsageError(f"--pool {name}: not a parameter of the gap models (they hold "
                             f"{', '.join(every)})")
    for law in GAP_LAWS:
        try:
            plan_pooling(datasets, [n for n in names if n in held[law]], held[law],
                         fixed=fixed_names, products=tuple(PRODUCTS))
        except ValueError as err:
            raise UsageError(str(err)) from None
    return names


def _population(fit, names):
    return {f"{n}_{part}": fit.summary[f"{n}_{part}"] for n in names
            for part in ("pop_mean", "pop_sd") if f"{n}_{part}" in fit.summary}


def pooling_summary(fits, ci_prob) -> dict:
    """The JSON's ``pooling`` block (empty without ``--pool``).

    ``names``; ``parameters``: per name its runs, scale, centred runs and spread prior
    (:func:`janssen.inference.pooling.report.pooled_json`, of the mu_differs fit: the
    runs and their centring are the data's, the same in every law); ``laws``: per law
    the population summaries (``NAME_pop_mean``, ``NAME_pop_sd``) and each run's value
    (``runs``: ``{run: {NAME: summary}}``); ``slopes``: what stays shared.
    """
    spec = fits["mu_differs"].spec
    if spec.pool is None:
        return {}
    names = list(spec.pool.names)
    return {"names": names, "parameters": pooled_json(spec),
            "laws": {law: {"population": _population(f, names),
                           "runs": run_summaries(f.spec, f.tree, ci_prob)}
                     for law, f in fits.items()},
            "slopes": "shared by every run (b_slider, and b_col in mu_differs, kappa in "
                      "K_moves); delta_b, kappa and K(V) are read at the population "
                      "medians of the pooled levels"}


def format_pooling(fits, ci_prob) -> str:
    """The report's per-run tables (mu_differs, whose delta_b is reported) and a line per
    other law with its population medians."""
    f = fits["mu_differs"]
    if f.spec.pool is None:
        return ""
    lines = ["runs (mu_differs fit):",
             format_runs(f.spec, f.summary, run_summaries(f.spec, f.tree, ci_prob), ci_prob)]
    for law in GAP_LAWS:
        if law == "mu_differs":
            continue
        pops = _population(fits[law], f.spec.pool.names)
        lines.append(f"{law}: " + ", ".join(
            f"{k} {v['mean']:.4g} ± {v['sd']:.2g}" for k, v in pops.items()))
    return "\n".join(lines)


def pooling_note(fits) -> str | None:
    """The verdict's sentence on pooling (None without ``--pool``)."""
    plan = fits["mu_differs"].spec.pool
    if plan is None:
        return None
    what = ", ".join(f"{n} over {len(plan.runs_of[n])} runs" for n in plan.names)
    return (f"Pooled across runs: {what}; the slopes are shared by every run, so delta_b "
            "compares slopes common to the runs, not one day's level.")
