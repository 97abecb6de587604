"""The misfit flag's false-alarm rate, measured on data simulated from the model.

:func:`simulation_study` simulates datasets with ``janssen simulate``'s
forward models and the bundled designs (:data:`STUDY_SCENES`, the values of
``data/make_data.sh``), fits each one and counts how often
:func:`janssen.inference.adequacy.assess` flags a misfit; with ``offset_N``
the data come from another model (a constant force offset) and the count is
the checks' power. It is validation tooling: the fitting pipeline never
imports it (it imports the pipeline), which keeps ``adequacy`` ↔ ``fitting``
free of a cycle.

    python -m janssen.inference.validation.adequacy_study [--sims N] [SCENE...]
"""

import argparse
import json
import os
import tempfile
import time
from importlib.resources import files
from pathlib import Path

import numpy as np

from ..adequacy import assess
from ..fitting import fit
from ..loading import load_dataset
from ..simulation import read_design, simulate

__all__ = ["STUDY_SCENES", "simulated_dataset", "simulation_study", "main"]

#: Scene -> (bundled design, truth, relative noise): data/make_data.sh's values.
STUDY_SCENES = {
    "column": ("column_height_16um.csv",
               {"K": 1.08, "mu_d_ref": 0.11023, "b": 0.012, "c_rh": 0.002663}, 0.005),
    "column_velocity": ("column_velocity_rh.csv",
                        {"K": 1.08, "mu_d_ref": 0.11023, "b": 0.012, "c_rh": 0.002663}, 0.005),
    "slider": ("slider_rh40.csv",
               {"mu_ref_slider": 0.09216, "b_slider": 0.027, "c_rh_slider": 0.0}, 0.03),
    "stickslip": ("stickslip.csv", {"K": 1.08, "mu_s0": 0.125, "beta_s": 0.018, "f_min": 6.92,
                                    "f_min_slope": 0.0, "sigma_f_min": 0.03}, 0.01),
    "tripod": ("tripod.csv", {"mu_s_static": 0.17}, 0.03),
    "static_janssen": ("static_janssen.csv", {"K": 1.08, "mu_s_static": 0.17}, 0.005),
    "slider_stickslip": ("slider_stickslip.csv", {"mu_s0_slider": 0.40, "beta_s_slider": 0.03},
                         0.01),
}
_SIM_SCENE = {"column": "column", "column_velocity": "column", "slider": "slider",
              "stickslip": "stickslip", "tripod": "static", "static_janssen": "static",
              "slider_stickslip": "slider_stickslip"}


def simulated_dataset(scene, seed, folder, *, offset_N=0.0):
    """One dataset simulated from the model with a bundled design (a loaded Dataset).

    ``offset_N`` adds a constant force to ``force_N`` (column scenes): data
    from another model, for the power of the checks.
    """
    design_name, truth, noise = STUDY_SCENES[scene]
    design = read_design(files("janssen.data") / "designs" / design_name)
    table = simulate(_SIM_SCENE[scene], design, params=truth, noise_rel=noise, seed=seed)
    if offset_N:
        table["force_N"] = table["force_N"].astype(float) + offset_N
    path = Path(folder) / f"{scene}_{seed}.csv"
    table.to_csv(path, index=False)
    return load_dataset(path)


def simulation_study(scene, *, sims=20, seed=0, draws=300, tune=300, chains=2,
                     offset_N=0.0, progress=None):
    """Fit ``sims`` datasets simulated from the model and count misfit flags.

    Returns
    -------
    dict
        ``{"scene", "sims", "flagged", "rate", "by_check": {NAME: count},
        "sampler_failed": count, "adequacy_s": mean seconds of :func:`assess`}``.
    """
    flagged, sampler_failed, by_check, seconds = 0, 0, {}, []
    with tempfile.TemporaryDirectory() as folder:
        for i in range(sims):
            ds = simulated_dataset(scene, 1000 * seed + i, folder, offset_N=offset_N)
            result = fit([ds], draws=draws, tune=tune, chains=chains, seed=i, predictive=False)
            start = time.perf_counter()
            report, _ = assess(result.spec, result.tree["posterior"])
            seconds.append(time.perf_counter() - start)
            flagged += not report["ok"]
            sampler_failed += not result.diagnostics["ok"]
            for name, c in report["checks"].items():
                by_check[name] = by_check.get(name, 0) + (c["ok"] is False)
            if progress:
                progress(i + 1, sims, flagged)
    return {"scene": scene, "sims": sims, "flagged": flagged, "rate": flagged / sims,
            "by_check": by_check, "sampler_failed": sampler_failed,
            "adequacy_s": float(np.mean(seconds)), "offset_N": offset_N}


def main(argv=None):
    """The false-alarm rates of the named scenes, one JSON line each.

    ``python -m janssen.inference.validation.adequacy_study [--sims N] [SCENE...]``
    """
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("scenes", nargs="*", default=list(STUDY_SCENES))
    parser.add_argument("--sims", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--offset-N", type=float, default=0.0)
    args = parser.parse_args(argv)
    for scene in args.scenes:
        res = simulation_study(scene, sims=args.sims, seed=args.seed, offset_N=args.offset_N)
        print(json.dumps(res), flush=True)


if __name__ == "__main__":
    main()
