"""Posterior summaries and the sampling diagnostics verdict.

The summary of each scalar parameter is the dict of DESIGN.md §6: mean, sd,
equal-tailed credible interval (``ci_low``, ``ci_high``) at ``ci_prob``,
bulk ESS and rank-normalised split R-hat (ArviZ 1's estimators, computed by
:mod:`.convergence` without importing ``arviz_stats``, whose LOO machinery costs
+2.9 s over NumPy; the estimators are the same).
"""

import math

import numpy as np

from .convergence import e_bfmi, ess_bulk, r_hat

__all__ = ["summarize", "diagnostics", "R_HAT_MAX", "ESS_BULK_MIN", "E_BFMI_MIN", "format_table",
           "format_footer", "draw_summary", "diagnostics_advice"]

#: Diagnostics thresholds (Vehtari et al. 2021: R-hat < 1.01, ESS > 100 per chain).
R_HAT_MAX = 1.01
ESS_BULK_MIN = 400
#: Smallest E-BFMI of a chain that passes (Betancourt 2016; Stan's and ``arviz_stats.diagnose``'s
#: ``bfmi_threshold``).
E_BFMI_MIN = 0.3


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def summarize(tree, names, *, ci_prob=0.94, mcmc=True) -> dict:
    """Summaries of the scalar posterior variables ``names``.

    Parameters
    ----------
    tree : xarray.DataTree
        Output of an engine (a ``posterior`` group with chain and draw dims).
    names : list of str
        Scalar variables to summarise.
    ci_prob : float
        Mass of the equal-tailed credible interval.
    mcmc : bool
        Whether ESS and R-hat are meaningful (False for independent draws
        from an approximation; they are then reported as the draw count and
        1.0 by ArviZ anyway, which we keep).

    Returns
    -------
    dict
        ``{name: {"mean", "sd", "ci_low", "ci_high", "ess_bulk", "r_hat"}}``.
    """
    posterior = tree["posterior"]
    tail = (1.0 - ci_prob) / 2.0
    out = {}
    for name in names:
        draws = np.asarray(posterior[name], float)
        draws = draws.reshape(draws.shape[0], -1)  # (chain, draw) of a scalar
        with np.errstate(invalid="ignore"):
            low, high = np.quantile(draws, [tail, 1.0 - tail])  # equal-tailed (ArviZ "eti")
        out[name] = {
            "mean": _finite(np.mean(draws)),
            "sd": _finite(np.std(draws, ddof=1)),
            "ci_low": _finite(low),
            "ci_high": _finite(high),
            "ess_bulk": _finite(ess_bulk(draws)),
            "r_hat": _finite(r_hat(draws)),
        }
    return out


def diagnostics(tree, summary: dict) -> dict:
    """Divergences, worst R-hat and ESS, tree-depth saturation, E-BFMI and the verdict ``ok``.

    The checks of ``arviz_stats.diagnose`` (CmdStan's ``diagnose``), with its
    thresholds: no divergence, no transition at the tree-depth cap
    (``tree_depth_saturated``, a count: those trajectories were cut short, so the
    chain explores slowly), every chain's E-BFMI at least :data:`E_BFMI_MIN`
    (``min_e_bfmi``), R-hat under :data:`R_HAT_MAX`; and a bulk ESS of at least
    :data:`ESS_BULK_MIN` (stricter than diagnose's 100 per chain). An engine
    without these statistics (the approximations) gives ``tree_depth_saturated``
    0 and ``min_e_bfmi`` None, which do not fail it.
    """
    stats = tree["sample_stats"] if "sample_stats" in tree.children else {}
    divergences = int(np.asarray(stats["diverging"]).sum()) if "diverging" in stats else 0
    saturated = (int(np.asarray(stats["reached_max_treedepth"]).sum())
                 if "reached_max_treedepth" in stats else 0)
    min_bfmi = None
    if "energy" in stats:
        energy = np.asarray(stats["energy"], float)
        if energy.ndim == 2 and energy.shape[1] > 2:
            min_bfmi = _finite(np.min(e_bfmi(energy)))
    r_hats = [s["r_hat"] for s in summary.values() if s["r_hat"] is not None]
    esss = [s["ess_bulk"] for s in summary.values() if s["ess_bulk"] is not None]
    max_r_hat = max(r_hats) if r_hats else None
    min_ess = min(esss) if esss else None
    ok = (divergences == 0 and saturated == 0
          and (min_bfmi is None or min_bfmi >= E_BFMI_MIN)
          and max_r_hat is not None and max_r_hat < R_HAT_MAX
          and min_ess is not None and min_ess >= ESS_BULK_MIN)
    return {"divergences": divergences, "max_r_hat": max_r_hat, "min_ess_bulk": min_ess,
            "tree_depth_saturated": saturated, "min_e_bfmi": min_bfmi, "ok": bool(ok)}


def diagnostics_advice(summary: dict, diagnostics: dict, *, draws: int) -> list[str]:
    """What to do about failed sampler diagnostics, a line each (empty when they pass).

    Names the parameter that sets the worst ESS and R-hat, and the ``--draws`` that
    would bring the bulk ESS to :data:`ESS_BULK_MIN` (it grows about linearly with
    the draws) with a fifth to spare. Divergences are told apart: more draws do not
    remove the bias they signal.
    """
    d = diagnostics
    if d["ok"]:
        return []
    lines = []
    if d["divergences"]:
        lines.append(f"{d['divergences']} divergent transitions: the sampler met curvature "
                     "it could not follow, and the draws may be biased; more draws do not "
                     "fix that (narrow a weakly identified parameter with --prior, or "
                     "check that the model suits these data)")
    if d.get("tree_depth_saturated"):
        lines.append(f"{d['tree_depth_saturated']} transitions reached the tree-depth cap: "
                     "their trajectories were cut short and the chains explore slowly "
                     "(a scale or a correlation the metric did not learn; a longer --tune "
                     "may help)")
    if d.get("min_e_bfmi") is not None and d["min_e_bfmi"] < E_BFMI_MIN:
        lines.append(f"E-BFMI {d['min_e_bfmi']:.2f} (under {E_BFMI_MIN}): the momenta move the "
                     "energy too little to explore the posterior's tails (heavy tails or a "
                     "funnel; reparameterise)")
    rated = {n: s for n, s in summary.items() if s.get("ess_bulk") is not None}
    if rated:
        worst = min(rated, key=lambda n: rated[n]["ess_bulk"])
        ess = rated[worst]["ess_bulk"]
        r_hats = {n: s["r_hat"] for n, s in rated.items() if s.get("r_hat") is not None}
        worst_r = max(r_hats, key=r_hats.get) if r_hats else None
        if ess < ESS_BULK_MIN or (worst_r and r_hats[worst_r] >= R_HAT_MAX):
            needed = int(math.ceil(draws * 1.2 * ESS_BULK_MIN / max(ess, 1.0) / 100) * 100)
            what = (f"bulk ESS of {worst} is {ess:.0f} (under {ESS_BULK_MIN})"
                    if ess < ESS_BULK_MIN else "")
            if worst_r and r_hats[worst_r] >= R_HAT_MAX:
                what += ("; " if what else "") + (f"R-hat of {worst_r} is "
                                                  f"{r_hats[worst_r]:.3f} (from {R_HAT_MAX})")
            lines.append(f"{what}: the chains are too short for these draws to be trusted; "
                         f"rerun with --draws {max(needed, draws + 100)}")
    return lines


def _fmt(x, width=11):
    if x is None:
        return f"{'—':>{width}}"
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e5):
        return f"{x:>{width}.3e}"
    return f"{x:>{width}.4g}"


def format_table(summary: dict, ci_prob: float, *, labels=None, notes=None) -> str:
    """The summary as an aligned text table (mean, sd, interval, ESS, R-hat).

    ``labels`` maps a name to the one shown (a level reported under its plain
    name, :func:`.conditions.table_notes`); ``notes`` adds a last column saying
    what a row refers to (its velocity and RH, the factors of a product).
    """
    labels, notes = labels or {}, notes or {}
    pct = f"{100 * ci_prob:g}%"
    # the name column as wide as the longest name (a record's predicted F_max is
    # named after its file), so the numbers stay in columns
    width = max([16, *(len(labels.get(n, n)) + 1 for n in summary)])
    head = (f"{'parameter':<{width}}{'mean':>11}{'sd':>11}{pct + ' low':>11}{pct + ' high':>11}"
            f"{'ess_bulk':>10}{'r_hat':>7}")
    head += "  refers to" if notes else ""
    lines = [head, "-" * len(head)]
    for name, s in summary.items():
        ess = f"{s['ess_bulk']:>10.0f}" if s.get("ess_bulk") is not None else f"{'—':>10}"
        rhat = f"{s['r_hat']:>7.3f}" if s.get("r_hat") is not None else f"{'—':>7}"
        note = f"  {notes[name]}" if name in notes else ""
        lines.append(f"{labels.get(name, name):<{width}}{_fmt(s['mean'])}{_fmt(s['sd'])}"
                     f"{_fmt(s['ci_low'])}{_fmt(s['ci_high'])}{ess}{rhat}{note}")
    return "\n".join(lines)


def format_footer(diagnostics: dict, adequacy: dict | None = None) -> str:
    """The lines under the table: the sampler's verdict, then the model's.

    The first line speaks of the sampler only ("diagnostics ok: …"); the
    second of whether the model describes the data ("model fits the data: …"
    or "model misfit: …", :func:`.adequacy.verdict`).
    """
    d = diagnostics
    word = "ok" if d["ok"] else "FAILED"
    r_hat = "—" if d["max_r_hat"] is None else f"{d['max_r_hat']:.3f}"
    ess = "—" if d["min_ess_bulk"] is None else f"{d['min_ess_bulk']:.0f}"
    extra = ""
    if d.get("tree_depth_saturated"):
        extra += f", {d['tree_depth_saturated']} at the tree-depth cap"
    if d.get("min_e_bfmi") is not None:
        extra += f", min E-BFMI {d['min_e_bfmi']:.2f}"
    lines = [f"diagnostics {word} (sampler): {d['divergences']} divergences, max R-hat "
             f"{r_hat}, min bulk ESS {ess}{extra}"]
    if adequacy and "verdict" in adequacy:
        lines.append(adequacy["verdict"])
    return "\n".join(lines)


def draw_summary(draws, ci_prob) -> dict:
    """``{mean, sd, ci_low, ci_high}`` of draws (equal-tailed interval, as the table)."""
    x = np.asarray(draws, float).ravel()
    low, high = np.quantile(x, [(1 - ci_prob) / 2, (1 + ci_prob) / 2])
    return {"mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "ci_low": float(low), "ci_high": float(high)}
