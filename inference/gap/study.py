"""The verdict's error rates: a confusion matrix over simulated truths (DESIGN.md §4).

Each case simulates the bundled designs (``data/designs/``: column at
H = 77 mm over 10–100 µm/s and RH 42–72 %, slider over 0.1–100 µm/s at RH 40 %,
tripod, static Janssen) with the bundled noise levels (column and static
Janssen 0.5 % on F, slider 3 % on µ, tripod 3 %), K_static = 1.08 and
µs = 0.17, and runs :func:`.run.run_gap` (no sensitivity refits):

=================  ==========================================================
``no_gap``         K = 1.08, the column's wall friction is the slider's law
                   (0.09216 + 0.027·log10 V)
``K_moves``        one wall law, and K(V) = 1.08·(V / 10 µm/s)^κ with the
                   model's κ = :data:`KAPPA_CASE` (K(100 µm/s) = 0.95): the
                   dynamic K meets the static K at the slowest column
                   velocity, the one configuration the static-K check passes
``mu_differs``     K = 1.08 constant, the column's own law whose level is
                   15 % above the slider's at 10 µm/s and whose b_col = 0.012
``paper_like``     the bundled truth (data/make_data.sh): K = 1.08, column
                   0.11023 + 0.012·log10 V + 0.002663·(RH − 40), slider as
                   above
``K_meets_below``  one wall law, K(V) = 1.08·(V / 1 µm/s)^κ, the same κ: K
                   moves and meets the static K a decade below the slowest
                   column velocity (K(10 µm/s) = 0.95)
``K_flow_const``   one wall law, K = :data:`K_FLOW` = 0.48 at every velocity
                   of the column, the static K 1.08: a constant flowing K that
                   is not the static one (0.48·b_slider = 1.08·0.012, the
                   paper's column slope)
=================  ==========================================================

The honest answers: ``no gap``; ``cannot separate`` for ``K_moves`` (a
column friction differing from the slider's in slope only, meeting it at
10 µm/s, gives the same forces); ``one wall law refuted`` for
``mu_differs``, ``K_meets_below`` and ``K_flow_const``: the static-K check
fails in all three, and it refutes only one wall law *with* K continuous
from rest to 10 µm/s; a column level of its own, a K that meets the static
K lower down and a constant flowing K ≠ static K give the same column forces,
so K or µ stays undecided. ``paper_like`` lies between (the bundled levels
cross near 16 µm/s, K(10 µm/s) = p/µ_slider ≈ 1.11 against 1.08).

The designs are read by the one reader of every CSV (:func:`.simulation.read_design`,
:func:`.reading.read_table`), as ``janssen simulate --design`` reads them.
"""

import argparse
import tempfile
import time
from pathlib import Path

import janssen.data
import numpy as np
import pandas as pd
from janssen.models import janssen_force

from ..loading import load_datasets
from ..simulation import read_design, simulate
from .compare import VERDICT_LABELS
from .run import run_gap

__all__ = ["CASES", "STATIC_K", "KAPPA_CASE", "V_MEET", "V_MEET_BELOW", "K_FLOW",
           "design_folder", "column_truth", "simulate_case", "confusion_matrix", "table",
           "main"]


#: The static K and µs of every case.
STATIC_K, MU_S_STATIC = 1.08, 0.17
_SLIDER = {"mu_ref_slider": 0.09216, "b_slider": 0.027, "c_rh_slider": 0.0}
#: κ of the cases where K moves, in the model's sense (K(V) ∝ V^κ, κ = d log10 K /
#: d log10 V, :func:`janssen.models.scenes.column_product`): K falls from 1.08 to 0.95 over
#: a decade, as the earlier linear −0.13 per decade did (log10(0.95/1.08) = −0.0557).
KAPPA_CASE = -0.0557
#: Where K(V) meets the static K [µm/s]: at the slowest column velocity (K_moves), and a
#: decade below it (K_meets_below).
V_MEET, V_MEET_BELOW = 10.0, 1.0
#: The constant flowing K of the K_flow_const case (the static K is STATIC_K).
K_FLOW = 0.48

#: The simulated truths of the study (module docstring). New cases go at the end: a
#: case's seeds follow its position, so the earlier cases keep theirs.
CASES = ("no_gap", "K_moves", "mu_differs", "paper_like", "K_meets_below", "K_flow_const")


def design_folder() -> Path:
    """The bundled designs (``data/designs`` of the repository)."""
    return Path(janssen.data.__file__).resolve().parent / "designs"


def _slider_mu(v):
    return _SLIDER["mu_ref_slider"] + _SLIDER["b_slider"] * np.log10(v)


def column_truth(case, v, rh):
    """The product p = K(V)·µ(V, RH) the column of ``case`` is simulated with (module
    docstring), at velocities ``v`` [µm/s] and humidities ``rh`` [%]."""
    d = np.log10(v)
    if case == "no_gap":
        return STATIC_K * _slider_mu(v)
    if case in ("K_moves", "K_meets_below"):
        meet = V_MEET if case == "K_moves" else V_MEET_BELOW
        return STATIC_K * (v / meet) ** KAPPA_CASE * _slider_mu(v)
    if case == "K_flow_const":
        return K_FLOW * _slider_mu(v)
    if case == "mu_differs":
        return STATIC_K * (1.15 * _slider_mu(V_MEET) + 0.012 * np.log10(v / V_MEET))
    if case == "paper_like":
        return STATIC_K * (0.11023 + 0.012 * d + 0.002663 * (rh - 40.0))
    raise ValueError(f"unknown case {case!r}; use one of {', '.join(CASES)}")


def simulate_case(case, folder, *, seed, designs=None) -> list:
    """Write the four files of one simulated dataset of ``case``; return their paths.

    ``designs``: a folder of the four design files (``column_velocity_rh.csv``,
    ``slider_rh40.csv``, ``tripod.csv``, ``static_janssen.csv``), by default the
    bundled ones; read by the reader of every CSV (any dialect it reads)."""
    designs, folder = Path(designs) if designs is not None else design_folder(), Path(folder)
    column = read_design(designs / "column_velocity_rh.csv")
    p = column_truth(case, column["velocity_um_s"].to_numpy(float),
                        column["rh_pct"].to_numpy(float))
    rng = np.random.default_rng([seed, 0xC0])
    force = janssen_force(column["height_mm"].to_numpy(float) * 1e-3, p=p)
    column = column.assign(force_N=force * np.exp(0.005 * rng.standard_normal(len(column))))
    slider = simulate("slider", read_design(designs / "slider_rh40.csv"), params=_SLIDER,
                      noise_rel=0.03, seed=seed + 1)
    tripod = simulate("static", read_design(designs / "tripod.csv"),
                      params={"mu_s_static": MU_S_STATIC}, noise_rel=0.03, seed=seed + 2)
    static = simulate("static", read_design(designs / "static_janssen.csv"),
                      params={"K": STATIC_K, "mu_s_static": MU_S_STATIC}, noise_rel=0.005,
                      seed=seed + 3)
    paths = []
    for name, frame in (("column", column), ("slider", slider), ("tripod", tripod),
                        ("static_janssen", static)):
        path = folder / f"{name}.csv"
        frame.to_csv(path, index=False)
        paths.append(path)
    return paths


def confusion_matrix(n_per_case, *, cases=CASES, seed=0, progress=None, **fit_kw):
    """How often each verdict comes out for each simulated truth.

    Parameters
    ----------
    n_per_case : int
        Simulated datasets per case.
    cases : sequence of str
    seed : int
        Dataset ``i`` of case ``j`` uses seed ``seed + 1000·j + 10·i``.
    progress : callable, optional
        Called with the list of runs so far after each dataset (the command
        line writes them out as it goes, so that a long study interrupted
        keeps what it did).
    **fit_kw
        Passed to :func:`run_gap` (engine, draws, tune, chains).

    Returns
    -------
    counts : DataFrame
        Rows: cases; columns: :data:`.compare.VERDICT_LABELS`.
    runs : list of dict
        case, seed, label, status, what LOO says of K or µ with a free level
        (``k_or_mu``), the static-K check (consistent, z), the decades below
        the slowest column velocity at which the moved tie passes, Δelpd
        (K_moves − mu_differs) and its se, K_moves's divergences, the laws whose
        sampling diagnostics failed, LOO rows without a fittable Pareto tail
        (:func:`.loo.psis_log_weights`), wall time.
    """
    runs, compiled = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for j, case in enumerate(cases):
            for i in range(n_per_case):
                s = seed + 1000 * j + 10 * i
                folder = Path(tmp) / f"{case}_{i}"
                folder.mkdir()
                try:
                    # Every dataset has the bundled design: the laws compiled for the
                    # first take the others' observations (a dataset costs sampling only).
                    result = run_gap(load_datasets(simulate_case(case, folder, seed=s)),
                                     sensitivity=(), anchors=(), seed=s, compiled=compiled,
                                     **fit_kw)
                    compiled = result.compiled
                except ValueError as err:
                    # A run that cannot finish is recorded as failed, not the end of the
                    # study. (arviz's PSIS on a stuck chain, "All tail values are the same",
                    # seeds 1160 and 1170, was one: now raw weights, k = inf, .loo.)
                    runs.append({"case": case, "seed": s, "label": "failed", "error": str(err)})
                    if progress is not None:
                        progress(runs)
                    continue
                f = result.findings
                km = result.differences["K_moves_vs_mu_differs"]
                runs.append({"case": case, "seed": s, "label": f["overall"],
                             "status": f["status"], "k_or_mu": f["k_or_mu"],
                             "static_K_consistent": f["one_wall_law"]["static_K_consistent"],
                             "z": f["one_wall_law"]["z"],
                             # decades below the slowest column velocity at which the
                             # moved static tie passes (the sensitivity report's rows)
                             "tie_passes_at_decades": " ".join(
                                 f"{t['decades_below_slowest']:g}"
                                 for t in result.sensitivity["static_tie"]
                                 if t["evaluated"] and t["static_K_consistent"]),
                             "delta_elpd": km["elpd_diff"], "delta_elpd_se": km["se"],
                             "divergences_K_moves":
                                 result.fits["K_moves"].diagnostics["divergences"],
                             "diagnostics_failed": ",".join(
                                 law for law, fit in result.fits.items()
                                 if not fit.diagnostics["ok"]),
                             "degenerate_tails": sum(i.get("degenerate_tails", 0)
                                                     for i in result.loo.values()),
                             "wall_s": result.timing["wall_s"]})
                if progress is not None:
                    progress(runs)
    frame = pd.DataFrame(runs)
    counts = (pd.crosstab(frame["case"], frame["label"])
              .reindex(index=list(cases), columns=[*VERDICT_LABELS, "failed"], fill_value=0))
    return counts, runs


def table(runs) -> "pd.DataFrame":
    """Counts per truth × verdict, with the static-K check's pass count (docs/gap.md,
    notebook 04)."""
    frame = pd.DataFrame(runs)
    cases = list(dict.fromkeys(frame["case"]))
    counts = (pd.crosstab(frame["case"], frame["label"])
              .reindex(index=cases, columns=[*VERDICT_LABELS, "failed"], fill_value=0))
    counts["static K passes"] = frame.groupby("case")["static_K_consistent"] \
        .apply(lambda x: int(x.fillna(False).astype(bool).sum())).reindex(cases)
    counts["n"] = frame.groupby("case").size().reindex(cases)
    return counts


def main(argv=None) -> int:
    """``python -m janssen.inference.gap.study N [--draws D --tune T --seed S --out RUNS.csv]``.

    Runs :func:`confusion_matrix` with ``N`` datasets per case and prints the
    table; ``--out`` writes one row per simulated dataset (the notebook's and
    docs/gap.md's table are made from it with :func:`table`).
    """
    parser = argparse.ArgumentParser(prog="python -m janssen.inference.gap.study")
    parser.add_argument("n_per_case", type=int)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--tune", type=int, default=300)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    start = time.perf_counter()

    def progress(runs):
        last = runs[-1]
        print(f"{len(runs)}: {last['case']} seed {last['seed']}: {last['label']} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
        if args.out:
            pd.DataFrame(runs).to_csv(args.out, index=False)

    _, runs = confusion_matrix(args.n_per_case, cases=tuple(args.cases.split(",")),
                               seed=args.seed, draws=args.draws, tune=args.tune, chains=2,
                               progress=progress)
    print(table(runs).to_string())
    print(f"{len(runs)} datasets in {time.perf_counter() - start:.0f} s "
          f"({args.draws} draws, {args.tune} tune, 2 chains)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
