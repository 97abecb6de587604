"""The wall-stress scene: what it holds, where it starts, and that it reads K apart from K·µ.

Data are simulated at the paper's values (``helpers.datasets.TRUTH``: K = 1.08,
µd_ref = 0.11023, b = 0.012, c_rh = 0.002663) through ``janssen simulate``'s code: a
column at 16 µm/s (RH 42 %, heights 10–150 mm, both directions, 0.5 % noise) and a
wall sensor at 10, 30, 50 and 70 mm of a 77 mm column at 0.1–100 µm/s (2 % noise).
A column alone identifies only p = K·µd, so K keeps its prior; with the wall
stresses K is measured. Cost: two small NUTS fits, ~25–35 s on two shared cores.
"""

import pytest
from helpers import datasets as sd
from janssen.inference.fitting import fit
from janssen.inference.loading import load_dataset, load_datasets
from janssen.models.priors import K_WEAK_PRIOR
from janssen.models.scenes import build_model, held_parameters

DRAWS = dict(draws=500, tune=500, chains=2, seed=11)
#: Largest miss of a posterior mean from the truth, in posterior sds (as test_fit_recovery).
MAX_MISS_SD = 3.0
T = sd.TRUTH
#: µd_ref of files at one RH (42 %): the level at V_ref and the files' own humidity.
MU_AT_42 = T["mu_d_ref"] + T["c_rh"] * 2.0


def _miss(summary, name, truth):
    s = summary[name]
    return (s["mean"] - truth) / s["sd"], f"{name}={truth:.5g}: {s['mean']:.5g} ± {s['sd']:.2g}"


def test_held_parameters_share_the_column_law(tmp_path):
    wall = load_dataset(sd.wall_stress(tmp_path))
    column = load_dataset(sd.column_heights(tmp_path))
    assert held_parameters([wall]) == ["K", "mu_d_ref", "b", "sigma_wall_stress"]
    joint = held_parameters([column, wall])
    assert joint.count("K") == 1 and joint.count("mu_d_ref") == 1 and joint.count("b") == 1
    assert {"sigma_column", "sigma_wall_stress"} <= set(joint)
    stated = load_dataset(sd.write(tmp_path, "sd.csv", wall.frame.assign(
        wall_stress_sd_Pa=0.02 * wall.frame["wall_stress_Pa"])))
    assert "sigma_wall_stress" not in held_parameters([stated])


def test_a_wall_stress_file_alone_starts_near_its_truth(tmp_path):
    """The data-driven start (the profile's curvature, then its level) lands within a few
    per cent of K and p; K and µ are not started at their priors' centres."""
    spec = build_model(load_datasets([sd.wall_stress(tmp_path, noise=0.0)]))
    p_ref = T["K"] * MU_AT_42
    assert spec.initvals["K"] == pytest.approx(T["K"], rel=0.05), spec.initvals
    assert spec.initvals["p"] == pytest.approx(p_ref, rel=0.05), spec.initvals
    assert spec.initvals["q_b"] == pytest.approx(T["K"] * T["b"], rel=0.2), spec.initvals


def test_wall_stresses_measure_K_and_the_joint_fit_recovers_K_and_mu_d_ref(tmp_path):
    """Under the weak K prior (sd 0.5, so that K comes from data, not from the paper's
    1.08 ± 0.05) a column alone leaves K near its prior's width (it sees K·µ only); with
    the wall stresses K's sd falls to the data's (2 % noise on 20 stresses: about
    0.02·K/√20 ≈ 0.005, widened by the correlation with p), and K, µd_ref and b are
    recovered. A scene that did not inform K would keep the sd ratio near 1."""
    weak = {"K": K_WEAK_PRIOR}
    column = sd.column_heights(tmp_path)
    alone = fit(load_datasets([column]), priors=weak, **DRAWS).summary["K"]
    result = fit(load_datasets([column, sd.wall_stress(tmp_path)]), priors=weak, **DRAWS)
    joint = result.summary["K"]
    ratio = joint["sd"] / alone["sd"]
    print(f"K sd: {alone['sd']:.4f} column alone, {joint['sd']:.4f} with wall stresses "
          f"(ratio {ratio:.4f})")
    assert alone["sd"] > 0.2, f"a column alone should not inform K: sd {alone['sd']:.3f}"
    assert ratio < 0.1, (f"the wall stresses should narrow K: sd {alone['sd']:.3f} alone, "
                         f"{joint['sd']:.4f} with them (ratio {ratio:.3f})")
    misses = [_miss(result.summary, n, v) for n, v in
              (("K", T["K"]), ("mu_d_ref", MU_AT_42), ("b", T["b"]))]
    bad = [f"{text} (off by {m:+.1f} sd)" for m, text in misses if abs(m) > MAX_MISS_SD]
    assert not bad, "; ".join(bad)
    assert result.diagnostics["divergences"] == 0, result.diagnostics
    assert result.diagnostics["max_r_hat"] < 1.02, result.diagnostics
