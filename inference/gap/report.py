"""Outputs of ``janssen gap``: the JSON object, the terminal report, the CSV tables."""

import json
import math
import textwrap
from pathlib import Path

import pandas as pd

from ..output import atomic_directory
from .compare import SEPARATION_MIN_ELPD, SEPARATION_SE
from .data import GAP_LAWS, GapResult
from .figures import gap_figures
from .pooling import format_pooling
from .verdict import mean_sd_text

__all__ = ["MODEL_KEYS", "WEIGHTS_NOTE", "finite_json", "gap_json", "format_report",
           "write_gap_outputs"]


#: What stacking weights are, printed with them (and in the JSON).
WEIGHTS_NOTE = ("stacking weights (Yao et al. 2018) are the mixture of the models' "
                "predictive distributions that predicts left-out rows best; they are not "
                "probabilities that a model is true, and between models that predict alike "
                "they swing to one side on small elpd differences")


MODEL_KEYS = ("elpd_loo", "se", "weight", "p_loo", "elpd_diff", "dse", "max_pareto_k",
              "max_pareto_k_psis", "n_high_k", "good_k", "moment_matched", "degenerate_tails",
              "n_observations")


def finite_json(value):
    """``value`` with every non-finite float as None: a k̂ of ±inf (:func:`.loo.psis_log_weights`)
    or an undefined R-hat would otherwise be written as ``Infinity`` / ``NaN``, which is not
    JSON."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def gap_json(result: GapResult) -> dict:
    """The JSON object of DESIGN.md §6 for ``janssen gap`` (plus context keys); non-finite
    numbers are null."""
    return finite_json(_gap_payload(result))


def _gap_payload(result: GapResult) -> dict:
    any_fit = result.fits["mu_differs"]
    return {
        "delta_b": result.delta_b,
        "kappa": result.kappa,
        "models": {law: {**{k: result.loo[law][k] for k in MODEL_KEYS if k in result.loo[law]},
                         "diagnostics": result.fits[law].diagnostics,
                         "parameters": result.fits[law].summary}
                   for law in GAP_LAWS},
        "sensitivity": result.sensitivity,
        "verdict": result.verdict,
        "findings": result.findings,
        "differences": result.differences,
        "b_slider": result.b_slider,
        "b_col": result.b_col,
        "notes": result.notes,
        "one_wall_law": result.one_wall_law,
        "weights_note": WEIGHTS_NOTE,
        "loo": {"method": "PSIS-LOO on the joint pointwise log-likelihood (all observed "
                          "variables concatenated), moment matching for high Pareto k; "
                          "stacking weights",
                "separation_rule": f"|Δelpd| > {SEPARATION_SE:g}·se(Δ) and |Δelpd| ≥ "
                                   f"{SEPARATION_MIN_ELPD:g}"},
        "engine": any_fit.engine,
        "ci_prob": result.ci_prob,
        "priors": {law: {k: str(v) for k, v in f.spec.priors.items()}
                   for law, f in result.fits.items()},
        "fixed": any_fit.spec.fixed,
        "constants": any_fit.spec.constants.as_dict(),
        "inputs": result.inputs,
        "timing": {k: round(v, 3) for k, v in result.timing.items()},
        **({"ignored_columns": result.ignored_columns} if result.ignored_columns else {}),
        **({"pooling": result.pooling} if result.pooling else {}),
    }


def _fmt(x, spec=".1f"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else format(x, spec)


def format_report(result: GapResult) -> str:
    """The terminal report: model table, delta_b, κ, sensitivity, verdict, notes."""
    pct = f"{100 * result.ci_prob:g}%"
    lines = [f"janssen gap: {' + '.join(Path(p).name for p in result.inputs)}, engine "
             f"{result.fits['shared'].engine}, {result.timing['wall_s']:.0f} s", ""]
    # Weights beside "cannot separate" invite over-reading: shown only when LOO separates.
    show_w = result.findings["separable"]
    head = (f"{'model':<12}{'elpd_loo':>10}{'se':>7}{'p_loo':>7}{'Δelpd':>8}{'dse':>6}"
            + (f"{'weight':>8}" if show_w else "") + f"{'max k':>7}  diagnostics")
    lines += [head, "-" * len(head)]
    for law in sorted(GAP_LAWS, key=lambda m: -result.loo[m]["elpd_loo"]):
        i, d = result.loo[law], result.fits[law].diagnostics
        diag = "ok" if d["ok"] else (f"FAILED ({d['divergences']} div, R-hat "
                                      f"{_fmt(d['max_r_hat'], '.3f')}, ESS "
                                      f"{_fmt(d['min_ess_bulk'], '.0f')})")
        lines.append(f"{law:<12}{i['elpd_loo']:>10.1f}{i['se']:>7.1f}{i['p_loo']:>7.1f}"
                     f"{i['elpd_diff']:>8.1f}{i['dse']:>6.1f}"
                     + (f"{i['weight']:>8.2f}" if show_w else "")
                     + f"{i['max_pareto_k']:>7.2f}  {diag}")
    lines += textwrap.wrap(("weight: " + WEIGHTS_NOTE + ".") if show_w else
                           "Stacking weights are not shown: LOO does not separate K_moves "
                           "from mu_differs, and weights between models that predict alike "
                           "swing on small elpd differences (they are in --json, with "
                           "weights_note).", 92)
    s = result
    lines += ["", f"{'':<28}{'mean':>9}{'sd':>9}{pct + ' low':>10}{pct + ' high':>10}"]
    for label, q in (("delta_b = b_slider − b_col", s.delta_b),
                     ("b_slider (mu_differs)", s.b_slider), ("b_col (mu_differs)", s.b_col),
                     ("kappa (K_moves)", s.kappa)):
        lines.append(f"{label:<28}{q['mean']:>9.4f}{q['sd']:>9.4f}{q['ci_low']:>10.4f}"
                     f"{q['ci_high']:>10.4f}")
    w = s.one_wall_law
    if w:
        lines += ["", f"one wall law: K(V) = p(V)/µ_slider(V) at RH "
                      f"{'—' if w['rh_pct'] is None else format(w['rh_pct'], 'g')} %"]
        lines.append(f"  {'V [µm/s]':>10}{'K mean':>9}{'sd':>8}{pct + ' low':>10}"
                     f"{pct + ' high':>10}")
        for k in w["K"]:
            lines.append(f"  {k['velocity_um_s']:>10g}{k['mean']:>9.3f}{k['sd']:>8.3f}"
                         f"{k['ci_low']:>10.3f}{k['ci_high']:>10.3f}")
        m, d = w["K_moves_by"], w["difference"]
        lines.append(f"  K moves by {m['mean']:+.3f} ± {m['sd']:.3f} per decade; static K "
                     f"{mean_sd_text(w['K_static'])} ({w['K_static']['source']}); "
                     f"K(slowest) − static K = {mean_sd_text(d)} (z {w['z']:+.1f}): "
                     + ("consistent" if w["static_K_consistent"] else "INCONSISTENT"))
        if w.get("rh_mismatch_pct"):
            lines.append(f"  column and slider {abs(w['rh_mismatch_pct']):g} % RH apart, no "
                         "humidity slope held: K(V) compares them across it")
    pooled = format_pooling(s.fits, s.ci_prob)
    lines += ["", pooled] if pooled else []
    lines += _sensitivity_lines(s)
    lines += ["", "verdict:"] + textwrap.wrap(s.verdict, 92, initial_indent="  ",
                                              subsequent_indent="  ")
    if s.notes:
        lines.append("notes:")
        for note in s.notes:
            lines += textwrap.wrap(note, 92, initial_indent="  - ", subsequent_indent="    ")
    return "\n".join(lines)


def _ratio_text(x):
    return "—" if x is None else f"{x:.2f}"


def _sensitivity_lines(s):
    """The sensitivity table: per setting each quantity's mean ± sd, its mean shift (in
    base sds) and its sd ratio to the base; then the static tie moved."""
    sens, lines = s.sensitivity, []
    if sens["settings"]:
        lines += ["", "sensitivity (the base draws reweighted to each setting's prior; "
                      "refitted where PSIS's k̂ > good_k; shift in base sds, sd× = sd over "
                      "the base sd):",
                  f"  {'setting':<16}{'prior':<52}{'delta_b':>17}{'shift':>7}{'sd×':>6}"
                  f"{'kappa':>17}{'shift':>7}{'sd×':>6}{'Δelpd se×':>10}  how      verdict",
                  f"  {'base':<16}{'':<52}{mean_sd_text(s.delta_b):>17}{'':>13}"
                  f"{mean_sd_text(s.kappa):>17}{'':>13}{'':>10}  {'':<9}"
                  f"{sens['base_verdict']}"]
        for key, v in sens["settings"].items():
            how = "refit" if v.get("refit") else "reweight"
            sh, r = v["shift_sd"], v.get("sd_ratio", {})
            lines.append(f"  {key:<16}{v['prior']:<52}{mean_sd_text(v['delta_b']):>17}"
                         f"{sh['delta_b']:>+7.2f}{_ratio_text(r.get('delta_b')):>6}"
                         f"{mean_sd_text(v['kappa']):>17}{sh['kappa']:>+7.2f}"
                         f"{_ratio_text(r.get('kappa')):>6}"
                         f"{_ratio_text(r.get('K_moves_vs_mu_differs')):>10}  {how:<9}"
                         f"{v['verdict']}")
        driven = [q for q, d in sens.get("prior_dependence", {}).items() if d["prior_driven"]]
        if driven:
            lines.append(f"  prior-driven widths: {', '.join(driven)} (an sd× beyond "
                         "1.25 either way under a prior-width setting)")
    ties = sens.get("static_tie") or []
    if ties:
        lines += ["", "static tie moved (the static-K check below the slowest column velocity):",
                  f"  {'V [µm/s]':>10}{'K mean':>9}{'sd':>8}{'z':>7}  check         verdict"]
        for t in ties:
            if not t["evaluated"]:
                lines.append(f"  {t['velocity_um_s']:>10g}  not evaluated: {t['why']}")
                continue
            check = "consistent" if t["static_K_consistent"] else "INCONSISTENT"
            lines.append(f"  {t['velocity_um_s']:>10g}{t['K']['mean']:>9.3f}"
                         f"{t['K']['sd']:>8.3f}{t['z']:>+7.1f}  {check:<14}{t['verdict']}")
    return lines


def _comparison_frame(result):
    rows = {law: {k: result.loo[law].get(k) for k in MODEL_KEYS} for law in GAP_LAWS}
    return pd.DataFrame(rows).T.rename_axis("model")


def _sensitivity_frame(result):
    rows = {"base": {"prior": "", "delta_b_mean": result.delta_b["mean"],
                     "delta_b_sd": result.delta_b["sd"], "kappa_mean": result.kappa["mean"],
                     "kappa_sd": result.kappa["sd"],
                     "verdict": result.sensitivity["base_verdict"]}}
    for key, v in result.sensitivity["settings"].items():
        ratio = v.get("sd_ratio", {})
        rows[key] = {"prior": v["prior"], "delta_b_mean": v["delta_b"]["mean"],
                     "delta_b_sd": v["delta_b"]["sd"], "kappa_mean": v["kappa"]["mean"],
                     "kappa_sd": v["kappa"]["sd"], "verdict": v["verdict"],
                     "delta_b_shift_sd": v["shift_sd"]["delta_b"],
                     "kappa_shift_sd": v["shift_sd"]["kappa"],
                     "delta_elpd_shift_se": v["shift_sd"].get("K_moves_vs_mu_differs_se"),
                     "delta_b_sd_ratio": ratio.get("delta_b"),
                     "kappa_sd_ratio": ratio.get("kappa"),
                     "delta_elpd_se_ratio": ratio.get("K_moves_vs_mu_differs"),
                     "reweighted": " ".join(v.get("reweighted", [])),
                     "refit": " ".join(v.get("refit", []))}
    for t in result.sensitivity.get("static_tie") or []:
        if t["evaluated"]:
            rows[f"tie_{t['velocity_um_s']:g}um_s"] = {
                "prior": f"static K tied at {t['velocity_um_s']:g} µm/s",
                "verdict": t["verdict"]}
    return pd.DataFrame(rows).T.rename_axis("setting")


def write_gap_outputs(result: GapResult, out_dir) -> list:
    """Posteriors (netCDF, one per model), tables (``runs.csv`` with ``--pool``), JSON and
    figures, all or nothing.

    Returns the names of the files written.
    """
    with atomic_directory(out_dir) as tmp:
        for law, f in result.fits.items():
            f.tree.to_netcdf(tmp / f"posterior_{law}.nc")
            pd.DataFrame(f.summary).T.rename_axis("parameter").to_csv(tmp / f"summary_{law}.csv")
        if result.pooling:  # --pool: one row per law, run and pooled parameter
            pd.DataFrame([{"law": law, "run": run, "parameter": name, **s}
                          for law, block in result.pooling["laws"].items()
                          for run, by_name in block["runs"].items()
                          for name, s in by_name.items()]).to_csv(tmp / "runs.csv", index=False)
        _comparison_frame(result).to_csv(tmp / "comparison.csv")
        _sensitivity_frame(result).to_csv(tmp / "sensitivity.csv")
        (tmp / "gap.json").write_text(json.dumps(gap_json(result), indent=2) + "\n")
        gap_figures(result, tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return names
