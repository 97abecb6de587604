"""``janssen design``: which measurement to make next, by expected information gain.

:func:`run_design` fits FILE... (a parameter target: :func:`janssen.inference.fitting.fit`;
``gap``: the three laws of :func:`janssen.inference.gap.run_gap`, without its
sensitivity refits), turns the posterior into :class:`~.draws.Block` s and calls
:func:`design_from_blocks`, which scores every menu candidate (:mod:`.estimators`),
prices it (:mod:`.cost`) and picks the recommended measurement or, within a budget,
a greedy batch: each pick the best gain per hour given the previous picks'
simulated data (the same outer draws carry every pick's data, so the batch's gain is
the joint one: ``EIG(A ∪ {c}) − EIG(A)``).
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np
from janssen.models.constants import PAPER
from janssen.models.priors import DEFAULT_PRIORS
from janssen.models.scenes import PRODUCTS, fixable_products, held_parameters
from janssen.models.stick import solve_stick_time

from ..errors import UsageError
from . import estimators
from .candidates import (
    gaussian_prediction,
    log_likelihood,
    needed_parameters,
    observation_scale,
    simulate_rows,
    stick_inputs,
)
from .cost import cost_hours, median_block
from .draws import block_from_fit, complete_block
from .menu import default_menu

__all__ = ["DesignResult", "design_from_blocks", "run_design", "posterior_after", "GAP_TARGET",
           "ONE_WALL_LAW_TARGET",
           "OUTER_DRAWS", "TARGET_LAWS", "MIN_GAIN_SE", "MIN_GAIN_NATS",
           "law_weights", "METHOD", "MIN_LAW_WEIGHT"]

#: The target name of the law question (shared, K_moves, mu_differs).
GAP_TARGET = "gap"
#: Outer draws (simulated experiments) per candidate, at most (per law for the gap).
OUTER_DRAWS = 400
#: A law of smaller weight gets no outer draws (its share of the MI is below 1e-9 nats
#: per nat of the others'); its draws still count in every p(y | law).
MIN_LAW_WEIGHT = 1e-9

METHOD = {
    "parameter": ("nested Monte Carlo on today's posterior draws: {outer} simulated "
                  "experiments (outer draws) per candidate, each reweighting the {inner} "
                  "inner draws by its likelihood (self-normalised importance sampling, inner "
                  "draws reused, the outer draw itself left out); EIG = mean of "
                  "½ log(Var_now/Var_after) of the target's marginal (Gaussian entropy); "
                  "eig_se from the spread over outer draws; where the reweighted draws "
                  "degenerate (ESS < {ess:g} for > {frac:.0%} of outer draws) the linearised "
                  "Gaussian (ensemble-Kalman) update of the draws' covariances, se by "
                  "bootstrap; each candidate's estimator is named. Measured error: within "
                  "2 % of the closed-form EIG of a linear-Gaussian slider (single candidates "
                  "and a batch), and over 20 simulated replicates the realised entropy "
                  "reduction of a refit matches the predicted EIG within its se"),
    "gap": ("nested Monte Carlo mutual information between the law (shared, K_moves, "
            "mu_differs) and the new data: {outer} simulated experiments per law, "
            "p(y | law) the mean of p(y | θ) over that law's {inner} draws (importance "
            "weights, inner draws reused, the outer draw left out), MI = H(π) − "
            "E[H(P(law | y))] with π today's pseudo-BMA weights exp(elpd_loo) of janssen "
            "gap's fits; eig_se from the spread over outer draws; parameters no law holds "
            "share one set of prior draws across the laws (so they separate nothing)"),
}


@dataclass
class DesignResult:
    """What :func:`design_from_blocks` found.

    Attributes
    ----------
    target : str
    method : str
    candidates : list of dict
        In the menu's order: ``conditions``, ``eig``, ``eig_se``, ``cost_h``,
        ``eig_per_h``, ``rank``, ``estimator``, ``ess_median`` and, for a parameter
        target, ``sd_now`` and ``sd_expected``; for the gap ``p_true_law`` (the expected
        posterior probability of the law that made the data).
    recommended : list of dict
        The pick (or the greedy batch): ``index`` (into the menu), ``conditions``,
        ``cost_h``, ``gain`` (its marginal EIG given the earlier picks), ``eig_total``
        and ``eig_total_se`` (the batch's joint EIG so far and its se).
    timing : dict
    notes : list of str
    from_prior : list of str
        Parameters the candidates need that the fit does not hold (drawn from priors).
    law_prior : dict
        The gap target's π (``{law: weight}``), else empty.
    extra : dict
        What the caller adds (today's verdict, the fit's summary).
    menu, blocks, constants
        The candidates scored, today's draws (completed from the priors) and the
        constants: what :func:`posterior_after` reweights.
    """

    target: str
    method: str
    candidates: list
    recommended: list
    timing: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    from_prior: list = field(default_factory=list)
    law_prior: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    menu: list = field(default_factory=list, repr=False)
    blocks: list = field(default_factory=list, repr=False)
    constants: object = PAPER


def law_weights(loo) -> dict:
    """Today's law probabilities from janssen gap's LOO: pseudo-BMA, ``∝ exp(elpd_loo)``.

    Not the stacking weights (``loo[law]["weight"]``): stacking optimises a predictive
    mixture and gives all the weight to one of two laws that predict alike, which is
    not a probability that a law holds (on the bundled files of ``janssen gap``: stacking
    0 / 0.03 / 0.97, pseudo-BMA 0 / 0.42 / 0.58 for an elpd difference of 0.3 ± 1.1,
    which the draws' Monte Carlo error moves between 0.2 and 0.6 from seed to seed).
    """
    elpd = {law: v["elpd_loo"] for law, v in loo.items()}
    top = max(elpd.values())
    w = {law: math.exp(e - top) for law, e in elpd.items()}
    total = sum(w.values())
    return {law: x / total for law, x in w.items()}


def _pool(blocks, law_prior, outer, rng):
    """Labels, log prior weights and outer draws (global indices) of the pooled draws."""
    sizes = [b.size for b in blocks]
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    labels = np.concatenate([np.full(s, k) for k, s in enumerate(sizes)])
    pi = np.asarray(law_prior if law_prior is not None else [1.0], float)
    with np.errstate(divide="ignore"):
        log_w0 = np.concatenate([np.full(s, math.log(p) - math.log(s) if p > 0 else -np.inf)
                                 for p, s in zip(pi, sizes, strict=True)])
    chosen = [starts[k] + rng.choice(s, size=min(outer, s), replace=False)
              for k, (p, s) in enumerate(zip(pi, sizes, strict=True)) if p > MIN_LAW_WEIGHT]
    return labels, log_w0, np.sort(np.concatenate(chosen)), starts


def _candidate_matrix(cand, blocks, labels, starts, outer, rng, constants):
    """``(y, log_lik)`` of a candidate: its observations at the outer draws (per block,
    simulated under that block's law) and their log likelihood under every pooled draw."""
    lls = []
    ys = np.empty((len(outer), int(cand.get("repeats", 1))))
    for k, block in enumerate(blocks):
        here = labels[outer] == k
        if here.any():
            ys[here] = simulate_rows(cand, block, outer[here] - starts[k], rng, constants)
    for block in blocks:
        lls.append(log_likelihood(cand, block, ys, constants))
    return ys, np.concatenate(lls, axis=1)


def _predictions(cands, block, constants):
    """Per-draw predictions ``(M, J)`` and noise variances ``(J,)`` of candidates (the
    mean of each candidate's repeats), for the Gaussian update; stick-slip on log F_max
    at ε = 0 (NaN where the draw predicts steady sliding) with noise σ²."""
    columns, noise = [], []
    for cand in cands:
        r = int(cand.get("repeats", 1))
        if cand["scene"] == "stickslip":
            x = stick_inputs(cand, block, constants)
            sol = solve_stick_time(velocity_um_s=x["velocity_um_s"],
                                   force_min_N=x["force_min_N"], height_m=x["height_m"],
                                   p_s0=x["p_s0"], q_s=x["q_s"], constants=constants)
            mean, sd = np.log(sol.force_max_N), x["sigma"]
        else:
            mean, sd = gaussian_prediction(cand, block, constants)
        columns.append(mean)
        noise.append(float(np.mean(sd * sd)) / r)
    return np.stack(columns, axis=1), np.asarray(noise)


class _Scorer:
    """EIG of sets of candidates on shared outer draws (one target)."""

    def __init__(self, blocks, target, law_prior, outer, rng, constants):
        self.blocks, self.target, self.rng, self.constants = blocks, target, rng, constants
        self.law_prior = law_prior
        self.labels, self.log_w0, self.outer, self.starts = _pool(
            blocks, None if target != GAP_TARGET else law_prior, outer, rng)
        if target != GAP_TARGET:
            self.t = np.asarray(blocks[0].values[target], float)

    def score(self, log_lik, cands) -> dict:
        if self.target == GAP_TARGET:
            out = estimators.gap_eig(log_lik, self.labels, self.log_w0, self.outer,
                                     self.law_prior)
            if out["degenerate"] > estimators.DEGENERATE_FRACTION:
                # no Gaussian stand-in for a discrete law: say so, the EIG is biased up
                return {**out, "estimator": "nested Monte Carlo (weights degenerate: EIG "
                                            "unreliable, biased up; more --draws)"}
            return {**out, "estimator": "nested Monte Carlo"}
        out = estimators.parameter_eig(log_lik, self.t, self.log_w0, self.outer)
        if out["degenerate"] > estimators.DEGENERATE_FRACTION:
            ess = out["ess_median"]
            f, noise = _predictions(cands, self.blocks[0], self.constants)
            out = estimators.linear_gaussian_eig(self.t, f, noise, self.rng)
            out["ess_median"] = ess
            return {**out, "estimator": "linear-Gaussian (importance weights degenerate)"}
        return {**out, "estimator": "importance"}


def _summarise(cand, score, cost, target):
    row = {"conditions": dict(cand), "eig": score["eig"], "eig_se": score["eig_se"],
           "cost_h": cost, "eig_per_h": score["eig"] / cost if cost > 0 else math.inf,
           "estimator": score["estimator"], "ess_median": score.get("ess_median")}
    row["conditions"].pop("cost_h", None)
    if target == GAP_TARGET:
        row["p_true_law"] = score["p_true_law"]
    else:
        row["sd_now"] = math.sqrt(score["var_now"])
        row["sd_expected"] = math.sqrt(score["var_after"])
    return row


#: The greedy batch stops when the best pick adds no more than this many standard errors
#: of the batch's EIG, or :data:`MIN_GAIN_NATS`: past that, lab hours buy noise.
MIN_GAIN_SE = 2.0
MIN_GAIN_NATS = 1e-3


def _greedy(scorer, matrices, rows, menu, budget_h):
    """Greedy batch within ``budget_h``: best marginal gain per hour, given the picks;
    it stops early when no candidate adds more than its Monte Carlo error."""
    picks, state, total, spent = [], None, 0.0, 0.0
    while True:
        best = None
        for i, ll in enumerate(matrices):
            cost = rows[i]["cost_h"]
            if i in [p["index"] for p in picks] or spent + cost > budget_h:
                continue
            joint = ll if state is None else state + ll
            cands = [menu[p["index"]] for p in picks] + [menu[i]]
            score = scorer.score(joint.astype(float), cands)
            gain = score["eig"] - total
            value = gain / cost if cost > 0 else math.inf
            if best is None or value > best[0]:
                best = (value, i, gain, score["eig_se"])
        if best is None or best[2] <= max(MIN_GAIN_SE * best[3], MIN_GAIN_NATS):
            return picks  # nothing left that adds more than its Monte Carlo error
        _, i, gain, se = best
        state = matrices[i] if state is None else state + matrices[i]
        total += gain
        spent += rows[i]["cost_h"]
        picks.append({"index": i, "conditions": rows[i]["conditions"],
                      "cost_h": rows[i]["cost_h"], "gain": gain, "eig_total": total,
                      "eig_total_se": se})


def design_from_blocks(blocks, menu, *, target, law_prior=None, budget_h=None,
                       outer=OUTER_DRAWS, seed=0, constants=PAPER, kinds=(),
                       priors=None) -> DesignResult:
    """Score every menu candidate by its EIG about ``target`` (module docstring).

    Parameters
    ----------
    blocks : list of Block
        Today's draws: one block (a parameter target) or one per law (``gap``).
    menu : list of dict
        Candidates (:func:`.menu.read_menu`, :func:`.menu.default_menu`).
    target : str
        A parameter or product the block holds, or ``"gap"``.
    law_prior : sequence of float, optional
        π of the gap's laws (the blocks' order).
    budget_h : float, optional
        Lab hours of the greedy batch; None: the one best candidate by EIG per hour.
    outer : int
        Outer draws per candidate (per law for the gap).
    seed : int
    constants : Constants
    kinds : iterable of str
        Fitted file kinds (the K prior rule of the prior-drawn parameters).
    priors : dict, optional
        The user's prior overrides.
    """
    start = time.perf_counter()
    rng = np.random.default_rng([seed, 0xDE5])
    if not menu:
        raise UsageError("the menu has no candidates")
    if target != GAP_TARGET and target not in blocks[0].values:
        held = sorted(k for k, v in blocks[0].values.items() if np.ndim(v) == 1)
        raise UsageError(f"--target {target}: not a parameter of the fitted model (it holds "
                         f"{', '.join(held)}), nor 'gap'")
    if target != GAP_TARGET and np.ndim(blocks[0].values[target]) == 0:
        raise UsageError(f"--target {target}: fixed by --set, nothing to learn")
    blocks = [complete_block(b, sorted({n for c in menu for n in needed_parameters(
        c["scene"], b)}), kinds=kinds, priors=priors, seed=seed) for b in blocks]
    scorer = _Scorer(blocks, target, law_prior, outer, rng, constants)
    medians = [median_block(b) for b in blocks]
    rows, matrices = [], []
    for cand in menu:
        # common random numbers: every candidate's noise from the same stream, so that
        # candidates are compared on the same simulated experiments (smooth EIG curves)
        _, ll = _candidate_matrix(cand, blocks, scorer.labels, scorer.starts, scorer.outer,
                                  np.random.default_rng([seed, 0xC0FFEE]), constants)
        cost = cost_hours(cand, medians[int(np.argmax(law_prior))] if law_prior is not None
                          else medians[0], constants)
        rows.append(_summarise(cand, scorer.score(ll, [cand]), cost, target))
        if budget_h is not None:
            matrices.append(ll.astype(np.float32))
    order = sorted(range(len(rows)), key=lambda i: -rows[i]["eig_per_h"])
    for rank, i in enumerate(order, start=1):
        rows[i]["rank"] = rank
    if budget_h is None:
        best = order[0]
        recommended = [{"index": best, "conditions": rows[best]["conditions"],
                        "cost_h": rows[best]["cost_h"], "gain": rows[best]["eig"],
                        "eig_total": rows[best]["eig"], "eig_total_se": rows[best]["eig_se"]}]
    else:
        recommended = _greedy(scorer, matrices, rows, menu, budget_h)
    from_prior = sorted({n for b in blocks for n in b.from_prior})
    notes = []
    if from_prior:
        notes.append("drawn from their priors (the fit does not hold them): "
                     + ", ".join(from_prior))
    if any(c["scene"] == "wall_stress" for c in menu) \
            and not any("sigma_wall_stress" in b.values and not isinstance(
                b.values["sigma_wall_stress"], float) for b in blocks):
        notes.append("wall stress noise: sigma_wall_stress = 3 % relative (no file holds "
                     "it; draws.WALL_STRESS_REL_SD)")
    if budget_h is not None and not recommended:
        notes.append(f"no candidate fits within --budget-h {budget_h:g}")
    fallback = sum(r["estimator"] != "importance" and r["estimator"] != "nested Monte Carlo"
                   for r in rows)
    if fallback:
        notes.append(f"{fallback} candidate(s) with degenerate importance weights (ESS < "
                     f"{estimators.ESS_MIN:g}): their EIG is the Gaussian update's, or flagged; "
                     "more --draws lets importance sampling resolve them")
    if not any(r["eig"] > 2.0 * r["eig_se"] for r in rows):
        notes.append("no candidate's EIG exceeds twice its Monte Carlo error: on this menu "
                     "no measurement is expected to teach anything about the target")
    kind = "gap" if target == GAP_TARGET else "parameter"
    method = METHOD[kind].format(outer=min(outer, blocks[0].size),
                                 inner=blocks[0].size,
                                 ess=estimators.ESS_MIN, frac=estimators.DEGENERATE_FRACTION)
    return DesignResult(target=target, method=method, candidates=rows,
                        recommended=recommended,
                        timing={"design_s": time.perf_counter() - start}, notes=notes,
                        from_prior=from_prior,
                        law_prior={} if law_prior is None else dict(zip(
                            ("shared", "K_moves", "mu_differs"), map(float, law_prior),
                            strict=True)),
                        menu=list(menu), blocks=blocks, constants=constants)


#: Targets held only by one of the gap's column laws: the fit is under that law.
TARGET_LAWS = {"kappa": "K_moves", "K_dyn": "K_moves", "b_col": "mu_differs",
               "one_wall_law": "mu_differs"}

#: The target of the gap's one-wall-law check (:func:`janssen.inference.gap.wall.one_wall_law`):
#: the draws of K(V_slowest) − K_static, K(V) = p(V)/µ_slider(V) from the ``mu_differs``
#: fit, the difference whose interval decides the check (DESIGN.md §4). Its EIG is the
#: expected information about the check: how much a measurement narrows that difference.
ONE_WALL_LAW_TARGET = "one_wall_law"


def _check_target_before_fitting(datasets, target, column_law):
    """Refuse (exit 2, before sampling) a parameter or product name this model does not
    hold; other names (derived quantities of the posterior) are checked after the fit."""
    try:
        held = held_parameters(datasets, column_law=column_law)
    except ValueError as err:
        raise UsageError(f"--target {target}: {err}") from None
    known = {*DEFAULT_PRIORS, *PRODUCTS.values()}
    if target in known and target not in held and target not in fixable_products(datasets,
                                                                                   held):
        raise UsageError(f"--target {target}: not a parameter of this model (it holds "
                         f"{', '.join(held)}), nor 'gap'")


def run_design(datasets, *, target, menu=None, budget_h=None, draws=500, chains=2, seed=0,
               priors=None, fixed=None, constants=None, outer=OUTER_DRAWS) -> DesignResult:
    """Fit ``datasets`` and design the next measurement (module docstring).

    ``menu`` None: :func:`.menu.default_menu`. ``draws`` and ``chains``: the fit's
    (each law's for the gap). Returns a :class:`DesignResult` whose ``extra`` holds
    today's ``summary`` (parameter target) or ``verdict`` and ``loo`` (gap).
    """
    from ..fitting import fit  # PyMC when a fit runs (fitting's module docstring)

    start = time.perf_counter()
    constants = constants or PAPER
    kinds = [ds.kind for ds in datasets]
    if budget_h is not None and not budget_h > 0:
        raise UsageError(f"--budget-h must be positive, got {budget_h:g}")
    if target == GAP_TARGET:
        # PyMC and ArviZ at the gap package's top: only for the gap target
        from ..gap import run_gap
        from ..gap.compare import short_verdict

        gap = run_gap(datasets, draws=draws, chains=chains, seed=seed, priors=priors,
                      fixed=fixed, constants=constants, sensitivity=(), anchors=(), ties=(),
                      moment_match=False)
        laws = ("shared", "K_moves", "mu_differs")
        blocks = [block_from_fit(gap.fits[law].spec, gap.fits[law].tree, datasets, law=law,
                                 anchor_decades=gap.fits[law].timing.get("settings", {}).get(
                                     "k_anchor_decades") or 0.0) for law in laws]
        pi = law_weights(gap.loo)
        law_prior = [pi[law] for law in laws]
        extra = {"verdict": gap.verdict, "verdict_short": short_verdict(gap.findings),
                 "loo": {law: {k: gap.loo[law][k] for k in ("elpd_loo", "se", "weight")}
                         for law in laws}}
    else:
        # κ, K_dyn and b_col exist under one of the gap's column laws: fit under it
        law = TARGET_LAWS.get(target, "own")
        _check_target_before_fitting(datasets, target, law)
        if target == ONE_WALL_LAW_TARGET and not {"tripod", "static_janssen"} & set(kinds):
            raise UsageError("--target one_wall_law: the data hold no static-K check (give "
                             "tripod or static Janssen files beside the column and slider)")
        result = fit(datasets, draws=draws, chains=chains, seed=seed, priors=priors,
                     fixed=fixed, constants=constants, predictive=False, column_law=law)
        anchor = result.spec.shared.get("k_anchor_decades")
        blocks = [block_from_fit(result.spec, result.tree, datasets, law=law,
                                 anchor_decades=0.0 if anchor is None
                                 else float(anchor.get_value()))]
        law_prior = None
        extra = {"summary": result.summary, "diagnostics": result.diagnostics}
        if target == ONE_WALL_LAW_TARGET:
            blocks[0].values[target], extra["one_wall_law"] = _one_wall_law_draws(
                result, kinds)
    fit_s = time.perf_counter() - start
    menu = menu if menu is not None else default_menu(blocks[0], kinds)
    out = design_from_blocks(blocks, menu, target=target, law_prior=law_prior,
                             budget_h=budget_h, outer=outer, seed=seed, constants=constants,
                             kinds=kinds, priors=priors)
    out.extra.update(extra, inputs=[str(ds.path) for ds in datasets])
    out.timing = {"wall_s": time.perf_counter() - start, "fit_s": fit_s, **out.timing}
    return out


def _one_wall_law_draws(result, kinds):
    """Draws of the check's difference K(V_slowest) − K_static (in the posterior's draw
    order, that of :func:`~.draws.block_from_fit`) and the check's summary."""
    # the gap package imports PyMC and ArviZ at its top: only for this target
    from ..gap.wall import one_wall_law

    summary, draws = one_wall_law(result, ci_prob=0.94,
                                  static_from_data="static_janssen" in kinds)
    difference = np.asarray(draws["K"][:, 0] - draws["K_static"], float)
    return difference, {k: summary[k] for k in ("K_slowest", "K_static", "difference", "z",
                                                "static_K_consistent", "rh_pct")}


def posterior_after(result: DesignResult, cand, observed) -> dict:
    """Today's draws reweighted by measured (or simulated) rows of a candidate.

    Parameters
    ----------
    result : DesignResult
        A design (its blocks are today's draws, completed from the priors).
    cand : dict
        The candidate measured (a menu row; its ``repeats`` are ignored).
    observed : array_like
        The rows' observations in the units of
        :data:`~.candidates.OBSERVED` (``wall_stress_Pa``, ``force_N``, ``mu``...).

    Returns
    -------
    dict
        ``ess`` of the weights and, for the gap, ``laws`` (``{law: probability}``);
        for a parameter target, ``mean`` and ``sd`` of the target after the rows.
        Importance reweighting: it says what the rows teach as far as today's draws
        can resolve it (a small ``ess`` means: refit).
    """
    y = observation_scale(cand["scene"], observed).reshape(1, -1)
    law_prior = list(result.law_prior.values()) if result.law_prior else [1.0]
    labels, log_w0, _, _ = _pool(result.blocks, law_prior, 1, np.random.default_rng(0))
    ll = np.concatenate([log_likelihood(cand, b, y, result.constants) for b in result.blocks],
                        axis=1)
    log_w = ll[0] + log_w0
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    out = {"ess": float(1.0 / np.sum(w * w))}
    if result.law_prior:
        out["laws"] = {law: float(w[labels == k].sum())
                       for k, law in enumerate(result.law_prior)}
    else:
        t = np.asarray(result.blocks[0].values[result.target], float)
        mean = float(w @ t)
        out.update(mean=mean, sd=float(math.sqrt(max(w @ (t * t) - mean * mean, 0.0))))
    return out
