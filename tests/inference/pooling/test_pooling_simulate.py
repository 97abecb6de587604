"""``janssen simulate --pool NAME=SD``: one value per run of the design (no fit; fast)."""

import numpy as np
import pandas as pd
import pytest
from janssen.inference import cli


def _design(tmp_path, runs=("a", "b", "c")):
    frame = pd.DataFrame({"run": np.repeat(runs, 4),
                          "velocity_um_s": np.tile([0.1, 1.0, 10.0, 100.0], len(runs))})
    path = tmp_path / "design.csv"
    frame.to_csv(path, index=False)
    return path


def test_each_run_gets_its_own_level(tmp_path, capsys):
    """Noise 0, b = 0: every row of a run holds that run's level, the levels differ from
    run to run and their log spread is of the order of SD (0.05)."""
    out = tmp_path / "out.csv"
    assert cli.main(["simulate", "slider", "--design", str(_design(tmp_path)), "--set",
                     "mu_ref_slider=0.14", "--set", "b_slider=0", "--pool",
                     "mu_ref_slider=0.05", "-o", str(out)]) == 0
    table = pd.read_csv(out)
    by_run = table.groupby("run")["mu"]
    assert (by_run.nunique() == 1).all(), table
    levels = by_run.first().to_numpy()
    assert len(set(levels)) == 3
    assert 0.001 < np.std(np.log(levels)) < 0.2, levels
    assert "runs: a mu_ref_slider=" in capsys.readouterr().err


@pytest.mark.parametrize("pool, design_has_runs, message", [
    ("mu_ref_slider=0.05", False, "--pool needs a run column in the design"),
    ("mu_ref_slider=-1", True, "expected NAME=SD with SD >= 0"),
    ("b_slider=0.01", True, "--pool b_slider: give the population value with --set"),
])
def test_refusals(tmp_path, capsys, pool, design_has_runs, message):
    design = _design(tmp_path)
    if not design_has_runs:
        pd.read_csv(design).drop(columns="run").to_csv(design, index=False)
    assert cli.main(["simulate", "slider", "--design", str(design), "--set",
                     "mu_ref_slider=0.14", "--pool", pool, "-o",
                     str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err, err
    assert not (tmp_path / "out.csv").exists()
