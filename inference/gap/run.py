"""``run_gap``: fit shared, K_moves and mu_differs to the same data and compare them."""

import time

from janssen.models.constants import PAPER

from .compare import short_verdict
from .data import GAP_LAWS, GapResult, classify, rh_values
from .fits import check_names, evaluate_laws, fit_laws
from .sensitivity import DEFAULT_SENSITIVITY, run_sensitivity
from .verdict import humidity_note, k_note, loo_note, sensitivity_sentence, verdict_text

__all__ = ["run_gap"]


def run_gap(datasets, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
            priors=None, fixed=None, constants=None, ci_prob=0.94,
            sensitivity=DEFAULT_SENSITIVITY, moment_match=True) -> GapResult:
    """Fit shared, K_moves and mu_differs to the same data and compare them.

    Parameters
    ----------
    datasets : list of Dataset
        A column file (several velocities), a slider file (several
        velocities), and optionally tripod and static Janssen files.
    engine, draws, tune, chains, seed, ci_prob
        As for :func:`janssen.inference.fitting.fit`, used for every fit.
    priors, fixed : dict, optional
        Prior overrides and fixed values; each model gets those of the
        parameters it holds.
    constants : Constants, optional
    sensitivity : sequence of (str, float)
        (parameter, factor on its prior sd) settings; each refits the models
        holding the parameter. ``()`` skips the sensitivity analysis.
    moment_match : bool
        Correct high-Pareto-k rows of LOO by moment matching.

    Returns
    -------
    GapResult
    """
    start = time.perf_counter()
    groups = classify(datasets)
    priors, fixed = dict(priors or {}), dict(fixed or {})
    held = check_names(datasets, priors, fixed)
    kw = dict(engine=engine, draws=draws, tune=tune, chains=chains, seed=seed,
              constants=constants or PAPER, ci_prob=ci_prob)
    fits = fit_laws(datasets, GAP_LAWS, held, kw, priors, fixed)
    loo_cache = {}
    infos, differences, (db, bs, bc, kappa), findings = evaluate_laws(fits, loo_cache, ci_prob,
                                                                  moment_match)
    sens = run_sensitivity(datasets, sensitivity, fits, held, kw, priors, fixed, loo_cache,
                        ci_prob, moment_match, (db, kappa, short_verdict(findings)))
    notes = [humidity_note(groups), k_note(groups, fits)]
    notes += [n for n in [loo_note(infos)] if n]
    notes += [f"Sensitivity skipped: {s}." for s in sens["skipped"]]
    bad = [law for law, f in fits.items() if not f.diagnostics["ok"]]
    if bad:
        notes.append(f"Sampling diagnostics failed for {', '.join(bad)}; rerun with more "
                     "--draws/--tune before trusting those numbers.")
    rh_signal = len(rh_values(groups["column"])) > 1
    verdict = verdict_text((db, bs, bc, kappa, differences, ci_prob), findings,
                       sensitivity_sentence(sens), rh_signal=rh_signal)
    return GapResult(fits=fits, loo=infos, differences=differences, delta_b=db, b_slider=bs,
                     b_col=bc, kappa=kappa, findings=findings, sensitivity=sens,
                     verdict=verdict, notes=notes, ci_prob=ci_prob,
                     inputs=[str(ds.path) for ds in datasets],
                     timing={"wall_s": time.perf_counter() - start})
