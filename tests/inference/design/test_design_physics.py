"""Physics sanity of the design: what a physicist expects the information to do.

- βs from stick-slip rows at 0.1–1 µm/s (``data/stickslip.csv``): a slower cycle
  (a longer stick time, a longer lever arm in log t) carries more information than a
  faster one, down to the apparatus' 5 nm/s, and more than any candidate up to the
  transition;
- the static Janssen product p = K·µs (``data/static_janssen.csv``): information
  grows with the filling height and saturates (the force F₋₁ → ρgπR²R/(2p) ∝ 1/p, so
  d log F/d log p → −1 and extra height adds nothing);
- (slow) the ``wall_stress`` candidate carries more information about the gap than
  any force-only candidate on the bundled files of ``janssen gap``.

Default tests: two small fits (2 × 300 draws), ~25 s with compiled models; the gap
one ~1 min (three laws).
"""

import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference.design import design_from_blocks, run_design
from janssen.inference.design.candidates import gaussian_prediction
from janssen.inference.design.draws import block_from_fit
from janssen.inference.fitting import fit, load_inputs
from janssen.models.constants import PAPER

DATA = REPO / "data"


def _fitted_block(paths, **kw):
    datasets = load_inputs(paths)
    result = fit(datasets, draws=300, chains=2, seed=11, predictive=False, **kw)
    return block_from_fit(result.spec, result.tree, datasets)


def _standardised_residuals(block, frame, scene, observed):
    """(observation − the candidates' mean prediction) / its noise, at the fitted rows,
    with the draws' median mean and noise: the candidates read the fit's law right
    when these look like unit normal noise."""
    out = []
    for _, row in frame.iterrows():
        cand = {"scene": scene, **{k: float(row[k]) for k in (
            "velocity_um_s", "rh_pct", "height_mm", "direction") if k in row}}
        mean, sd = gaussian_prediction(cand, block, PAPER)
        out.append((observed(row) - np.median(mean)) / np.median(sd))
    return np.asarray(out)


def _log_force(row):
    return np.log(row["force_N"])


def test_the_column_candidate_reads_the_fitted_law():
    path = DATA / "column_velocity_rh.csv"
    z = _standardised_residuals(_fitted_block([path]), pd.read_csv(path), "column",
                                _log_force)
    assert np.sqrt(np.mean(z * z)) < 2.0, f"rms standardised residual {np.sqrt(np.mean(z * z)):.2f}"


def test_slower_stick_slip_carries_more_information_on_beta_s(tmp_path):
    frame = pd.read_csv(DATA / "stickslip.csv")
    part = frame[frame["velocity_um_s"].between(0.1, 1.0)]
    path = tmp_path / "stickslip_0.1_to_1.csv"
    part.to_csv(path, index=False)
    block = _fitted_block([path])
    slow = (0.005, 0.02, 0.1)
    fast = (0.5, 1.0, 2.0, 3.0)          # up to the transition (steady from 4 µm/s)
    menu = [{"scene": "stickslip", "velocity_um_s": v, "rh_pct": 45.0, "height_mm": 77.0,
             "repeats": 2} for v in (*slow, *fast)]
    rows = design_from_blocks([block], menu, target="beta_s", seed=2).candidates
    eig = {c["conditions"]["velocity_um_s"]: c for c in rows}
    for a, b in zip(slow, slow[1:], strict=False):
        assert eig[a]["eig"] - eig[b]["eig"] > 2 * (eig[a]["eig_se"] + eig[b]["eig_se"]), \
            f"EIG at {a} µm/s {eig[a]['eig']:.3f} not above that at {b} µm/s {eig[b]['eig']:.3f}"
    best_fast = max(fast, key=lambda v: eig[v]["eig"])
    assert eig[0.005]["eig"] > eig[best_fast]["eig"], \
        f"5 nm/s: {eig[0.005]['eig']:.3f}, {best_fast} µm/s: {eig[best_fast]['eig']:.3f}"
    # and the slow cycle costs its stick time: hours, not the fast one's minutes
    assert eig[0.005]["cost_h"] > 5 * eig[1.0]["cost_h"]


def test_static_janssen_information_on_p_grows_with_height_and_saturates():
    block = _fitted_block([DATA / "static_janssen.csv"])
    heights = (10.0, 20.0, 40.0, 80.0, 160.0, 320.0, 640.0)
    menu = [{"scene": "static_janssen", "height_mm": h, "direction": -1.0, "repeats": 3}
            for h in heights]
    rows = design_from_blocks([block], menu, target="p_static", seed=3).candidates
    eig = [c["eig"] for c in rows]
    se = max(c["eig_se"] for c in rows)
    assert all(b > a - se for a, b in zip(eig, eig[1:], strict=False)), eig
    rise = eig[4] - eig[0]
    assert rise > 10 * se, f"no growth from 10 to 160 mm: {eig}"
    assert eig[-1] - eig[-2] < 0.1 * rise, f"no saturation from 320 to 640 mm: {eig}"


@pytest.mark.slow
def test_wall_stress_beats_every_force_only_candidate_on_the_gap():
    files = [DATA / n for n in ("column_velocity_rh.csv", "slider_rh40.csv", "tripod.csv",
                                "static_janssen.csv")]
    from janssen.inference.gap import load_in_order

    result = run_design(load_in_order(files), target="gap", draws=300, seed=5, outer=200)
    # each law's candidates read that law: its own column and slider rows fit it
    for block in result.blocks:
        for name, scene, observed in (("column_velocity_rh.csv", "column", _log_force),
                                      ("slider_rh40.csv", "slider", lambda r: r["mu"])):
            z = _standardised_residuals(block, pd.read_csv(DATA / name), scene, observed)
            rms = np.sqrt(np.mean(z * z))
            assert rms < 2.0, f"{block.law}: {name} rms standardised residual {rms:.2f}"
    wall = [c for c in result.candidates if c["conditions"]["scene"] == "wall_stress"]
    force = [c for c in result.candidates if c["conditions"]["scene"] != "wall_stress"]
    best_wall, best_force = max(wall, key=lambda c: c["eig"]), max(force, key=lambda c: c["eig"])
    assert best_wall["eig"] - best_force["eig"] > 2 * (best_wall["eig_se"]
                                                       + best_force["eig_se"]), \
        f"wall stress {best_wall['eig']:.3f} ± {best_wall['eig_se']:.3f} against " \
        f"{best_force['conditions']} {best_force['eig']:.3f} ± {best_force['eig_se']:.3f}"
