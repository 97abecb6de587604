"""A wall-stress file lets the gap tell K from µ where the forces cannot (DESIGN.md §4, §7).

The truth is the simulation study's ``K_moves`` case (:mod:`janssen.inference.gap.study`):
one wall law (the column's wall friction is the slider's, 0.09216 + 0.027·log10 V) and
K(V) = 1.08·(V / 10 µm/s)^κ, κ = −0.0557, so that the column strengthens like the paper's
(b_col ≈ 0.012 with K constant). Files: the bundled column (77 mm, 10–100 µm/s, RH
42–72 %, 0.5 % noise) and slider (0.1–100 µm/s, 3 %) designs, and the bundled wall-stress
design (sensors at 10–70 mm, 0.1–100 µm/s) read by a sensor with 2 % log-normal noise,
σ_rr = K(V)·σ_zz(H − z; K(V)·µ(V)), computed here with the forward model.

On the forces alone the study's honest answer is "cannot separate" (a column friction
differing from the slider's in slope gives the same forces); with the wall stresses the
verdict must favour K_moves by more than 2 standard errors of the elpd difference and
recover κ. Cost: two run_gap calls (three NUTS fits each, 500 draws, no sensitivity),
about 2 minutes on two shared cores: slow. The labels the findings give with and without
wall stresses are checked without sampling (well under a second).
"""

import numpy as np
import pytest
from janssen.inference.gap import compare, study, verdict
from janssen.inference.gap.run import run_gap
from janssen.inference.loading import load_datasets
from janssen.inference.simulation import read_design
from janssen.models.janssen import log_wall_stress

BUDGET = dict(draws=500, chains=2, seed=1, sensitivity=(), anchors=(), ties=())
#: Relative noise of the simulated wall sensor (the bundled file's).
WALL_NOISE = 0.02


def _wall_stress_file(folder, *, seed):
    design = read_design(study.design_folder() / "wall_stress.csv")
    v = design["velocity_um_s"].to_numpy(float)
    k_of_v = study.STATIC_K * (v / study.V_MEET) ** study.KAPPA_CASE
    p = study.column_truth("K_moves", v, design["rh_pct"].to_numpy(float))
    stress = np.exp(log_wall_stress(design["height_mm"].to_numpy(float) * 1e-3,
                                    design["sensor_height_mm"].to_numpy(float) * 1e-3,
                                    K=k_of_v, p=p))
    rng = np.random.default_rng([seed, 0x5A11])
    noisy = stress * np.exp(WALL_NOISE * rng.standard_normal(len(design)))
    path = folder / "wall_stress.csv"
    design.assign(wall_stress_Pa=noisy).to_csv(path, index=False)
    return path


#: A gap whose static-K check failed (the summary :func:`.wall.one_wall_law` gives, the
#: keys the findings read) and a free-level comparison that separates (Δelpd 45 ± 8).
FAILED_CHECK = {"K_moves_by": {"mean": -0.12}, "moves": True, "static_K_consistent": False,
                "z": 5.0, "K_slowest": {"velocity_um_s": 10.0}, "K_static": {"mean": 1.08},
                "rh_mismatch_pct": None}
SEPARATED = {"shared_vs_best": {"elpd_diff": -40.0, "se": 6.0, "best": "K_moves"},
             "K_moves_vs_mu_differs": {"elpd_diff": 45.0, "se": 8.0}}
DELTA_B = {"mean": 0.015, "sd": 0.001, "ci_low": 0.013, "ci_high": 0.017}


def test_with_wall_stresses_the_separating_comparison_decides_K_or_mu():
    """On forces alone a failed static-K check leaves K or µ undecided whatever LOO says
    (a level of its own, a K meeting the static K lower down and a constant flowing K give
    the same forces); with wall stresses, which measure K in flow, the comparison decides."""
    forces = compare.decide(DELTA_B, SEPARATED, FAILED_CHECK)
    measured = compare.decide(DELTA_B, SEPARATED, FAILED_CHECK, k_in_flow=True)
    assert forces["overall"] == compare.REFUTED and forces["undecided"], forces
    assert measured["overall"] == "K_moves" and measured["undecided"] is None, measured
    assert "K continuous from rest" in measured["refuted"], measured["refuted"]
    assert compare.short_verdict(measured) == "gap; favours K_moves"
    words = verdict.wall_sentence({**FAILED_CHECK, "difference": {"mean": 0.1, "sd": 0.02},
                                   "K_slowest": {"velocity_um_s": 10.0, "mean": 1.2, "sd": 0.01},
                                   "K_static": {"mean": 1.08, "sd": 0.05, "source": "prior"},
                                   "K_moves_by": {"mean": -0.12, "ci_low": -0.13,
                                                  "ci_high": -0.11}}, measured, 0.94)
    assert "the wall stresses decide: K_moves" in words and "Not decided" not in words, words


@pytest.mark.slow
def test_wall_stresses_let_the_gap_name_K_moves(tmp_path):
    column, slider, _, _ = study.simulate_case("K_moves", tmp_path, seed=5)
    wall = _wall_stress_file(tmp_path, seed=5)
    forces = run_gap(load_datasets([column, slider]), **BUDGET)
    measured = run_gap(load_datasets([column, slider, wall]), **BUDGET)
    before = forces.differences["K_moves_vs_mu_differs"]
    after = measured.differences["K_moves_vs_mu_differs"]
    print(f"elpd(K_moves) − elpd(mu_differs): forces {before['elpd_diff']:+.1f} ± "
          f"{before['se']:.1f}, with wall stresses {after['elpd_diff']:+.1f} ± {after['se']:.1f}")
    assert not forces.findings["separable"], (
        f"forces alone should not separate K from µ here: {before}")
    assert measured.findings["status"] == "gap", measured.findings
    assert measured.findings["overall"] == "K_moves", measured.findings
    assert measured.findings["separable"] and measured.findings["favoured"] == "K_moves", (
        f"with wall stresses the verdict should favour K_moves: {after}, "
        f"{measured.findings}")
    assert "wall stresses read the flowing K" in measured.verdict, measured.verdict
    kappa = measured.kappa
    miss = (kappa["mean"] - study.KAPPA_CASE) / kappa["sd"]
    assert abs(miss) < 3, (f"κ = {kappa['mean']:.4f} ± {kappa['sd']:.4f} against "
                           f"{study.KAPPA_CASE} (off by {miss:+.1f} sd)")
    assert kappa["sd"] < 0.25 * forces.kappa["sd"], (
        f"the wall stresses should narrow κ: sd {forces.kappa['sd']:.4f} on the forces, "
        f"{kappa['sd']:.4f} with them")
