"""``--compare`` and the pooled SBC (slow: ``-m slow``).

``test_compare_prefers_partial_pooling_for_a_new_run``: six slider runs whose levels
differ (Normal(0.140, 0.008), 24 rows each, 1 % noise) give 2 + 3 + 18 fits (PSIS-LOO's
three, leave-one-run-out's 3 × 6): about 55 s on two idle cores. Partial pooling must
predict a new run best and complete pooling (one level for all) must lose by many se.

``test_pooled_sbc_is_calibrated``: ``janssen sbc slider_pooled`` with 40 simulations
(about 1-2 min on two cores): every ranked parameter's ECDF p-value above 0.01 / 8 (the
project's slow SBC threshold, tests/inference/validation/test_calibration.py: 1 %
Bonferroni over the eight ranked parameters).
"""

import numpy as np
import pandas as pd
import pytest
from helpers.datasets import write
from janssen.inference.fitting import fit
from janssen.inference.loading import load_datasets
from janssen.inference.pooling.compare import compare_pooling
from janssen.inference.simulation import simulate
from janssen.inference.validation.calibration import run_sbc
from janssen.models.constants import PAPER

DRAWS = dict(draws=500, tune=500, chains=2, seed=5)


@pytest.mark.slow
def test_compare_prefers_partial_pooling_for_a_new_run(tmp_path):
    levels = np.random.default_rng(31).normal(0.140, 0.008, 6)
    design = pd.DataFrame({"velocity_um_s": np.repeat(np.logspace(-1, 2.5, 8), 3)})
    paths = [write(tmp_path, f"run{i}.csv",
                   simulate("slider", design, params={"mu_ref_slider": m, "b_slider": 0.02},
                            noise_rel=0.01, seed=i))
             for i, m in enumerate(levels)]
    datasets = load_datasets(paths)

    def fit_run(files, *, pool=("mu_ref_slider",), mode="partial"):
        return fit(files, pool=pool, pool_mode="none" if mode == "none" else "partial",
                   **DRAWS)

    out = compare_pooling(datasets, ("mu_ref_slider",), fit_run(datasets), fit_run, PAPER)
    print(out["verdict"], {m: round(v["elpd"], 1) for m, v in
                           out["leave_one_run_out"].items()})
    assert out["new_run_best"] == "partial", out["verdict"]
    loro = out["leave_one_run_out"]
    lost = -loro["complete"]["elpd_diff"] / loro["complete"]["dse"]
    assert lost > 2, f"complete pooling loses by only {lost:.1f} se: {loro['complete']}"
    assert out["loo"]["complete"]["elpd_loo"] < out["loo"]["partial"]["elpd_loo"], out["loo"]


@pytest.mark.slow
def test_pooled_sbc_is_calibrated():
    result = run_sbc("slider_pooled", sims=40, seed=1, workers=2)
    assert result["completed"] == 40, result["failed"]
    alpha = 0.01 / len(result["parameters"])
    low = {n: p["p_value"] for n, p in result["parameters"].items() if p["p_value"] < alpha}
    assert not low, f"ranks not uniform: {low}"
