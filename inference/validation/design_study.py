"""Does ``janssen design`` predict what a measurement teaches? Predicted against realised.

:func:`design_study` repeats, from known truths (``b_slider`` drawn uniformly on
0.01–0.04, ``mu_ref_slider`` on 0.08–0.11, ``sigma_slider`` = 0.04): simulate a
slider run of 8 rows at 0.5–5 µm/s (``janssen simulate``'s forward model), fit it,
design the next measurement on a 5-candidate menu (:data:`STUDY_MENU`, target
``b_slider``), simulate the recommended candidate and one other drawn at random from
the truth, refit with each, and record the realised entropy reduction of b's
marginal, ½ log(Var_before / Var_after) of the refits' draws, beside the predicted EIG.
On average the realised reduction should match the predicted (within its standard
error), and the recommended should beat the random candidate in most replicates.

:func:`design_benchmark` prints the run times the issue asks for: a 5-candidate menu on
one parameter target and the gap target on the four bundled files of ``janssen gap``
(figures, not assertions). Validation tooling: the pipeline never imports it.

    python -m janssen.inference.validation.design_study [--replicates N] [--benchmark]
"""

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from janssen.data import path as data_path

from ..fitting import fit, load_inputs
from ..reuse import across_fits
from ..simulation import simulate

__all__ = ["STUDY_MENU", "BASE_VELOCITIES_UM_S", "design_study", "format_design_study",
           "design_benchmark", "main"]

#: The study's menu: slider runs of 3 rows over the apparatus' velocities, each priced
#: 1 h so that the recommendation is the most informative candidate (the cost model
#: would favour the cheap fast runs; the study tests the information, not the prices).
STUDY_MENU = [{"scene": "slider", "velocity_um_s": v, "repeats": 3, "cost_h": 1.0}
              for v in (0.005, 0.05, 1.0, 10.0, 100.0)]
#: The base run's velocities (two rows each) [µm/s].
BASE_VELOCITIES_UM_S = (0.5, 1.0, 2.0, 5.0)
SIGMA_SLIDER = 0.04


def _rows(velocities, truth, seed):
    design = pd.DataFrame({"velocity_um_s": np.asarray(velocities, float)})
    return simulate("slider", design, params=truth, noise_rel=SIGMA_SLIDER, seed=seed)


def _variance(frame, folder, name, draws, seed):
    path = Path(folder) / f"{name}.csv"
    frame.to_csv(path, index=False)
    result = fit(load_inputs([path]), draws=draws, chains=2, seed=seed, predictive=False)
    return float(np.var(np.asarray(result.tree["posterior"]["b_slider"]).reshape(-1))), result


def _replicate(i, rng, draws, outer, folder):
    from ..design import run_design  # Numba's solvers with the design package

    truth = {"mu_ref_slider": float(rng.uniform(0.08, 0.11)),
             "b_slider": float(rng.uniform(0.01, 0.04))}
    base = _rows(np.repeat(BASE_VELOCITIES_UM_S, 2), truth, seed=1000 + i)
    path = Path(folder) / f"base_{i}.csv"
    base.to_csv(path, index=False)
    design = run_design(load_inputs([path]), target="b_slider", menu=STUDY_MENU, draws=draws,
                        seed=i, outer=outer)
    var_before = design.candidates[0]["sd_now"] ** 2
    best = design.recommended[0]["index"]
    other = int(rng.choice([k for k in range(len(STUDY_MENU)) if k != best]))
    out = {"truth_b": truth["b_slider"]}
    for role, k in (("recommended", best), ("random", other)):
        cand = STUDY_MENU[k]
        new = _rows([cand["velocity_um_s"]] * cand["repeats"], truth, seed=2000 + 10 * i + k)
        var_after, _ = _variance(pd.concat([base, new], ignore_index=True), folder,
                                 f"{role}_{i}", draws, seed=i)
        out[role] = {"velocity_um_s": cand["velocity_um_s"],
                     "predicted": design.candidates[k]["eig"],
                     "predicted_se": design.candidates[k]["eig_se"],
                     "realised": 0.5 * math.log(var_before / var_after)}
    return out


def design_study(*, replicates=20, draws=500, outer=300, seed=0, log=None) -> dict:
    """Run the study (module docstring).

    Returns
    -------
    dict
        ``rows`` (one per replicate), and per role (``recommended``, ``random``) the mean
        predicted and realised EIG with the se of their mean difference; ``wins`` (the
        share of replicates where the recommended's realised gain beats the random's),
        ``wall_s``.
    """
    start = time.perf_counter()
    rng = np.random.default_rng([seed, 0x57])
    rows = []
    with tempfile.TemporaryDirectory() as folder, across_fits():
        for i in range(replicates):
            rows.append(_replicate(i, rng, draws, outer, folder))
            if log:
                r = rows[-1]
                log(f"replicate {i + 1}/{replicates}: recommended "
                    f"{r['recommended']['velocity_um_s']:g} µm/s predicted "
                    f"{r['recommended']['predicted']:.3f} realised "
                    f"{r['recommended']['realised']:.3f}; random "
                    f"{r['random']['velocity_um_s']:g} µm/s predicted "
                    f"{r['random']['predicted']:.3f} realised {r['random']['realised']:.3f}")
    summary = {"rows": rows, "replicates": replicates}
    for role in ("recommended", "random"):
        pred = np.array([r[role]["predicted"] for r in rows])
        real = np.array([r[role]["realised"] for r in rows])
        diff = real - pred
        summary[role] = {"predicted_mean": float(pred.mean()), "realised_mean": float(real.mean()),
                         "difference_mean": float(diff.mean()),
                         "difference_se": float(diff.std(ddof=1) / math.sqrt(len(diff)))}
    summary["wins"] = float(np.mean([r["recommended"]["realised"] > r["random"]["realised"]
                                     for r in rows]))
    summary["wall_s"] = time.perf_counter() - start
    return summary


def format_design_study(summary) -> str:
    """The study's table (one line per replicate) and its summary lines."""
    lines = [f"{'rep':>3} {'truth b':>8} | {'recommended V':>13} {'pred':>6} {'real':>6} | "
             f"{'random V':>9} {'pred':>6} {'real':>6}"]
    for i, r in enumerate(summary["rows"], start=1):
        a, b = r["recommended"], r["random"]
        lines.append(f"{i:>3} {r['truth_b']:>8.4f} | {a['velocity_um_s']:>13g} "
                     f"{a['predicted']:>6.3f} {a['realised']:>6.3f} | {b['velocity_um_s']:>9g} "
                     f"{b['predicted']:>6.3f} {b['realised']:>6.3f}")
    for role in ("recommended", "random"):
        s = summary[role]
        lines.append(f"{role}: mean predicted EIG {s['predicted_mean']:.3f} nats, mean realised "
                     f"{s['realised_mean']:.3f}, realised − predicted "
                     f"{s['difference_mean']:+.3f} ± {s['difference_se']:.3f}")
    lines.append(f"recommended beats random in {summary['wins']:.0%} of "
                 f"{summary['replicates']} replicates; {summary['wall_s']:.0f} s")
    return "\n".join(lines)


def design_benchmark(*, draws=500, log=print) -> dict:
    """Wall times of ``janssen design`` (module docstring); returns them [s]."""
    from ..design import run_design  # Numba's solvers with the design package
    from ..gap import load_in_order  # PyMC with the gap package

    out = {}
    menu = [{"scene": "stickslip", "velocity_um_s": v, "rh_pct": 45.0, "height_mm": 77.0,
             "repeats": 2} for v in (0.005, 0.05, 0.5)] + [
        {"scene": "wall_stress", "velocity_um_s": 1.0, "sensor_height_mm": 38.0, "repeats": 3},
        {"scene": "slider", "velocity_um_s": 1.0, "repeats": 3}]
    with across_fits():
        for label, run in (
                ("5-candidate menu, target beta_s, data/stickslip.csv", lambda: run_design(
                    load_inputs([data_path("stickslip.csv")]), target="beta_s", menu=menu,
                    draws=draws)),
                ("default menu, target gap, the four files of janssen gap", lambda: run_design(
                    load_in_order([data_path(n) for n in (
                        "column_velocity_rh.csv", "slider_rh40.csv", "tripod.csv",
                        "static_janssen.csv")]), target="gap", draws=draws))):
            start = time.perf_counter()
            result = run()
            wall = time.perf_counter() - start
            out[label] = {"wall_s": wall, "fit_s": result.timing["fit_s"],
                          "design_s": result.timing["design_s"],
                          "candidates": len(result.candidates)}
            log(f"{label}: {wall:.1f} s (fit {result.timing['fit_s']:.1f} s, design "
                f"{result.timing['design_s']:.1f} s, {len(result.candidates)} candidates)")
    return out


def main(argv=None) -> int:
    """``python -m janssen.inference.validation.design_study``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replicates", type=int, default=20)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--benchmark", action="store_true", help="the run times instead")
    args = parser.parse_args(argv)
    if args.benchmark:
        design_benchmark(draws=args.draws)
        return 0
    print(format_design_study(design_study(replicates=args.replicates, draws=args.draws,
                                           log=print)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
