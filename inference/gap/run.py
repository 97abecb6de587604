"""``run_gap``: fit shared, K_moves and mu_differs to the same data and compare them."""

import time

from janssen.models.constants import PAPER

from ..fitting import ignored_columns
from .compare import short_verdict
from .data import GAP_LAWS, GapResult, classify, rh_values
from .fits import check_names, compile_laws, evaluate_laws, fit_laws
from .pooling import check_pool, pooling_note, pooling_summary
from .reference import check_reference
from .sensitivity import (
    DEFAULT_ANCHORS,
    DEFAULT_SENSITIVITY,
    DEFAULT_TIES,
    run_sensitivity,
    tie_sensitivity,
    width_dependence,
)
from .verdict import (
    gap_assumption,
    humidity_note,
    k_note,
    loo_note,
    rh_mismatch_note,
    sensitivity_sentence,
    verdict_text,
    wall_sentence,
)
from .wall import one_wall_law

__all__ = ["run_gap"]


def run_gap(datasets, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
            priors=None, fixed=None, constants=None, ci_prob=0.94,
            sensitivity=DEFAULT_SENSITIVITY, anchors=DEFAULT_ANCHORS, ties=DEFAULT_TIES,
            moment_match=True, compiled=None, reweight=True, pool=()) -> GapResult:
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
    anchors : sequence of str
        ``"slowest"`` / ``"fastest"``: K_moves refitted with its prior on
        K(V) at that column velocity. ``()`` skips them.
    ties : sequence of float
        Decades below the slowest column velocity at which the static-K
        check is repeated (:func:`.sensitivity.tie_sensitivity`, no refit).
        ``()`` skips them.
    moment_match : bool
        Correct high-Pareto-k rows of LOO by moment matching.
    reweight : bool
        Sensitivity settings by Pareto-smoothed importance reweighting of the
        base draws, a refit only where k̂ says it is unreliable
        (:mod:`.reweight`); False refits every law a setting touches.
    compiled : dict, optional
        ``{law: CompiledLaw}`` of an earlier run on a dataset of the same
        design (``result.compiled``): its compiled models take these data,
        so the run costs sampling only (the simulation study,
        :mod:`.study`).
    pool : iterable of str
        Parameters with one value per run (a file, or a ``run`` value), drawn from a
        population, in every law (``--pool``, :mod:`.pooling`): the levels
        ``mu_d_ref``, ``mu_ref_slider``, ``mu_s_static`` and the noise terms; the slopes
        stay shared.

    Returns
    -------
    GapResult

    Raises
    ------
    UsageError
        A V_ref (``constants.v_ref_um_s``) at which a fitted friction level
        touches its positivity bound (:func:`.reference.check_reference`); a
        ``pool`` name refused (:func:`.pooling.check_pool`, before any compile).
    """
    start, cpu = time.perf_counter(), [time.process_time()]
    groups = classify(datasets)
    priors, fixed = dict(priors or {}), dict(fixed or {})
    pool = tuple(pool or ())
    held = check_names(datasets, priors, fixed, pool)
    pool = check_pool(datasets, pool, held, fixed)
    constants = constants or PAPER
    kw = dict(engine=engine, draws=draws, tune=tune, chains=chains, seed=seed, ci_prob=ci_prob)
    compiled = compile_laws(datasets, GAP_LAWS, held, priors, fixed, constants,
                            compiled=compiled, pool=pool)
    compile_s = time.perf_counter() - start
    cpu.append(time.process_time())
    fits = fit_laws(compiled, GAP_LAWS, kw)
    fits_s = time.perf_counter() - start - compile_s
    cpu.append(time.process_time())
    check_reference(fits)
    loo_cache = {}
    static_from_data = any(ds.kind == "static_janssen" for ds in groups["static"])
    infos, differences, (db, bs, bc, kappa), findings = evaluate_laws(
        fits, loo_cache, ci_prob, moment_match, static_from_data=static_from_data,
        compiled=compiled)
    findings["gap_assumes"] = gap_assumption(fits, (bs, bc), static_from_data)
    base_s = time.perf_counter() - start
    cpu.append(time.process_time())
    wall, wall_draws = one_wall_law(fits["mu_differs"], ci_prob=ci_prob,
                                    static_from_data=static_from_data)
    sens = run_sensitivity(compiled, sensitivity, anchors, fits, held, kw, priors, fixed,
                           loo_cache, ci_prob, moment_match,
                           (db, kappa, short_verdict(findings),
                            differences["K_moves_vs_mu_differs"]),
                           static_from_data=static_from_data, reweight=reweight)
    sens.update(tie_sensitivity(fits["mu_differs"], findings, ties, ci_prob))
    own = {"kappa": fits["K_moves"].spec.priors["kappa"]} \
        if "kappa" in fits["K_moves"].spec.priors else {}
    sens["prior_dependence"] = width_dependence(sens["settings"], own,
                                                {"delta_b": db, "kappa": kappa})
    sensitivity_s = time.perf_counter() - start - base_s
    cpu.append(time.process_time())
    notes = [humidity_note(groups), k_note(groups, fits)]
    notes += [n for n in [loo_note(infos), rh_mismatch_note(wall)] if n]
    notes += [f"Sensitivity skipped: {s}." for s in sens["skipped"]]
    if not wall["slider_covers"]:
        notes.append("One wall law: the slider was not measured over the whole column range; "
                     "µ_slider is extrapolated by its log law there.")
    bad = [law for law, f in fits.items() if not f.diagnostics["ok"]]
    if bad:
        notes.append(f"Sampling diagnostics failed for {', '.join(bad)}; rerun with more "
                     "--draws/--tune before trusting those numbers.")
    rh_signal = len(rh_values(groups["column"])) > 1
    verdict = verdict_text((db, bs, bc, kappa, differences, ci_prob), findings,
                           sensitivity_sentence(sens), rh_signal=rh_signal,
                           wall=wall_sentence(wall, findings, ci_prob))
    pooled = pooling_note(fits)
    verdict = f"{verdict} {pooled}" if pooled else verdict
    return GapResult(fits=fits, loo=infos, differences=differences, delta_b=db, b_slider=bs,
                     b_col=bc, kappa=kappa, findings=findings, sensitivity=sens,
                     verdict=verdict, notes=notes, ci_prob=ci_prob,
                     inputs=[str(ds.path) for ds in datasets],
                     # base_s = compile_s + base_fits_s + LOO and findings of the base fits
                     timing={"wall_s": time.perf_counter() - start, "compile_s": compile_s,
                             "base_fits_s": fits_s, "base_s": base_s,
                             "sensitivity_s": sensitivity_s,
                             "refits": sum(len(v["refit"]) for v in sens["settings"].values()),
                             "reweighted": sum(len(v["reweighted"])
                                               for v in sens["settings"].values()),
                             # CPU seconds of this process per phase: on a shared machine
                             # the wall times above stretch with the load, these do not.
                             **{f"{phase}_cpu_s": b - a for phase, a, b in zip(
                                 ("compile", "base_fits", "base_loo", "sensitivity"),
                                 cpu[:-1], cpu[1:], strict=True)}},
                     one_wall_law=wall, wall_draws=wall_draws, compiled=compiled,
                     ignored_columns=ignored_columns(datasets),
                     pooling=pooling_summary(fits, ci_prob))
