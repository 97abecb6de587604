"""Tall columns: a 9 m column read in metres, its likelihood and its fit (issue 29).

A 9 m silo is a Janssen column (Janssen's law was made for silos). In the paper's
18 mm tube it is H/R = 500 and x = 2KµH/R ≈ 140, where exp(x) ≈ 1e61: the
likelihood works on log F (log exprel, DESIGN.md §2), which stays exact there and
to x = 10⁴, for both directions and for a silo's radius as for the tube's.

What is proved (≈ 40 s, most of it the short fit's compile and draws):

- the column scene's log density and gradient are finite, and equal a NumPy
  evaluation of the same Normal on log F, for a 9 m column of the 18 mm tube
  (x ≈ 140) and of a 3 m-radius silo, ε = ±1, at products K·µ that put x up to 10⁴;
- a file of heights from 2 cm to 9 m written in ``height_m`` fits with short draws
  and gives back the K·µ it was drawn with (within 3 posterior sd), without
  divergences; the 9 m rows, saturated at ρgπR²λ, pin λ = R/(2Kµ).
"""

import numpy as np
import pandas as pd
import pytest
from janssen.inference.fitting import fit
from janssen.inference.loading import load_dataset, load_datasets
from janssen.models import PAPER
from janssen.models.janssen import janssen_argument, janssen_force, log_janssen_force
from janssen.models.scenes import build_model

#: The truth of the simulated file: the bundled column's K·µd at V_ref (data/README.md).
P_TRUE = 1.08 * 0.13
#: Heights [m], from a short column to the 9 m silo.
HEIGHTS_M = np.array([0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 4.0, 9.0])
#: Relative force noise of the simulated file (on log F), and the one the likelihood
#: test fixes.
NOISE, SIGMA = 0.02, 0.05
#: A silo's radius [m] (a 6 m-wide silo: H/R = 3 at 9 m).
SILO_RADIUS_M = 3.0


def _column_file(tmp_path, *, direction, forces):
    path = tmp_path / "tall.csv"
    pd.DataFrame({"height_m": HEIGHTS_M, "direction": direction,
                  "force_N": forces}).to_csv(path, index=False)
    return path


@pytest.mark.parametrize("radius_m", [PAPER.radius_m, SILO_RADIUS_M], ids=["tube", "silo"])
@pytest.mark.parametrize("direction", [1, -1])
def test_likelihood_of_a_9_m_column_is_finite_and_exact_to_x_1e4(tmp_path, radius_m,
                                                                  direction):
    """The column scene's log likelihood at products p = K·µ that put x = 2pH/R from
    ~1 to 10⁴ at 9 m equals the Normal on log F computed here in NumPy (1e-12), and
    its log density has a finite gradient."""
    constants = PAPER.with_values(radius_m=radius_m)
    # Forces the reader accepts (≤ 10 kN): the tube's saturated ε = −1 column. Only the
    # likelihood's arithmetic is tested, so the same forces serve every case.
    forces = janssen_force(HEIGHTS_M, p=P_TRUE, direction=-1)
    ds = load_dataset(_column_file(tmp_path, direction=direction, forces=forces))
    assert ds.frame["height_mm"].max() == 9000.0, ds.frame["height_mm"]
    spec = build_model([ds], fixed={"sigma_column": SIGMA, "K": 1.08}, constants=constants)
    model = spec.model
    assert [v.name for v in model.value_vars] == ["p_log__"], model.value_vars
    loglik = model.compile_logp(vars=model.observed_RVs)
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    for p in (P_TRUE, 10.0, 1e4 * radius_m / (2 * 9.0)):  # the last: x = 10⁴ at 9 m
        point = {"p_log__": np.log(p)}
        x = janssen_argument(9.0, p=p, constants=constants)
        mu = log_janssen_force(HEIGHTS_M, p=p, direction=direction, constants=constants)
        z = (np.log(forces) - mu) / SIGMA
        expected = float(np.sum(-0.5 * z**2 - np.log(SIGMA * np.sqrt(2 * np.pi))))
        got = float(loglik(point))
        assert got == pytest.approx(expected, rel=1e-12), f"x = {x:.4g}: {got} vs {expected}"
        assert np.isfinite(logp(point)) and np.all(np.isfinite(dlogp(point))), (
            f"x = {x:.4g}: logp {logp(point)}, gradient {dlogp(point)}")


def test_a_9_m_column_in_height_m_fits_and_gives_back_its_product(tmp_path):
    rng = np.random.default_rng(4)  # its 9 draws: rms 1.02
    forces = janssen_force(HEIGHTS_M, p=P_TRUE, direction=-1) * np.exp(
        NOISE * rng.standard_normal(HEIGHTS_M.size))
    path = _column_file(tmp_path, direction=-1, forces=forces)
    result = fit(load_datasets([path]), draws=300, tune=300, chains=2, seed=3,
                 predictive=False)
    s = result.summary["p"]
    assert all(np.isfinite(s[k]) for k in ("mean", "sd", "ci_low", "ci_high")), s
    miss = (s["mean"] - P_TRUE) / s["sd"]
    assert abs(miss) < 3, f"p = {s['mean']:.5g} ± {s['sd']:.2g} against {P_TRUE}: {miss:+.1f} sd"
    assert s["sd"] < 0.05 * P_TRUE, f"p's sd {s['sd']:.3g} is not sharp: the rows do pin it"
    assert result.diagnostics["divergences"] == 0, result.diagnostics
