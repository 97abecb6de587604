"""``janssen fit TRACE.csv ...``: fits straight from raw force records.

Simulated traces at four velocities (known K·µs0, K·βs; the simulator of
models/trace.py) are reduced to their slip events and fitted as the
stick-slip scene; the aging rate must be recovered. About 20 s.
"""

import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference.fitting import fit, load_inputs
from janssen.models.trace import simulate_trace

K, MU_S0, BETA_S, F_MIN = 1.08, 0.135, 0.018, 6.7445


def write_trace(tmp_path, velocity, *, seed, duration_s):
    sim = simulate_trace(velocity_um_s=velocity, duration_s=duration_s, sample_rate_hz=20,
                         height_m=0.077, p_s0=K * MU_S0, q_s=K * BETA_S, force_min_N=F_MIN,
                         force_min_sd_N=0.02, noise_sd_N=0.003, seed=seed)
    path = tmp_path / f"trace_{velocity:g}.csv"
    sim.trace.assign(velocity_um_s=velocity).to_csv(path, index=False)
    return path, sim


@pytest.fixture(scope="module")
def traces(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("traces")
    plan = [(0.05, 30000), (0.3, 6000), (1.0, 2000), (5.0, 400)]
    return [write_trace(tmp, v, seed=i, duration_s=d) for i, (v, d) in enumerate(plan)]


def test_traces_become_stickslip_rows_one_per_cycle(traces):
    datasets = load_inputs([p for p, _ in traces])
    assert [d.kind for d in datasets] == ["stickslip"] * 4
    for d, (_, sim) in zip(datasets, traces, strict=True):
        n_true = int(np.isfinite(sim.events["t_stick_s"]).sum())
        assert abs(len(d.frame) - n_true) <= 2, f"{len(d.frame)} cycles found, {n_true} true"
        assert (d.frame["force_max_N"] > d.frame["force_min_N"]).all()


def test_fit_from_traces_recovers_the_aging_rate(traces):
    result = fit(load_inputs([p for p, _ in traces]), draws=400, tune=400, chains=2, seed=3)
    s = result.summary
    for name, truth in (("beta_s", BETA_S), ("p_s0", K * MU_S0)):
        lo, hi = s[name]["ci_low"], s[name]["ci_high"]
        miss = (s[name]["mean"] - truth) / s[name]["sd"]
        assert lo <= truth <= hi, f"{name}={truth} not in [{lo:.5g}, {hi:.5g}] ({miss:+.1f} sd)"


def test_steady_trace_becomes_one_column_row(tmp_path):
    t = np.arange(0, 60, 0.01)
    force = 7.378 + 0.003 * np.random.default_rng(0).normal(size=t.size)
    path = tmp_path / "steady.csv"
    pd.DataFrame({"time_s": t, "force_N": force, "velocity_um_s": 50.0}).to_csv(path,
                                                                               index=False)
    (d,) = load_inputs([path])
    assert d.kind == "column" and len(d.frame) == 1
    assert abs(d.frame["force_N"].iloc[0] - 7.378) < 1e-3
    assert d.frame["height_mm"].iloc[0] == 77.0


def test_a_record_reports_only_the_columns_it_lacks(traces, tmp_path):
    """A record's slip events supply F_min and F_max: its fit assumes the height
    (none in the file) and one humidity, never "no F_min observed"; a record
    with a height column assumes no height."""
    from janssen.inference.loading import assumptions

    (real,) = load_inputs([REAL / "spring_slider_k168_v1100.csv"])
    said = " | ".join(assumptions(real))
    assert "no height_mm" in said and "no rh_pct" in said, said
    assert "force_min_N" not in said, f"a record's events give F_min, yet: {said}"
    path, _ = traces[2]
    with_height = tmp_path / "with_height.csv"
    pd.read_csv(path).assign(height_mm=80.0).to_csv(with_height, index=False)
    (d,) = load_inputs([with_height])
    assert d.frame["height_mm"].iloc[0] == 80.0
    said = " | ".join(assumptions(d))
    assert "no height_mm" not in said and "force_min_N" not in said, said
    t = np.arange(0, 60, 0.01)
    steady = tmp_path / "steady.csv"
    noise = 0.003 * np.random.default_rng(0).normal(size=t.size)
    pd.DataFrame({"time_s": t, "force_N": 7.378 + noise,
                  "velocity_um_s": 50.0}).to_csv(steady, index=False)
    (d,) = load_inputs([steady])
    said = " | ".join(assumptions(d))
    assert d.kind == "column" and "no direction" in said, f"{d.kind}: {said}"
    assert "no velocity_um_s" not in said, said


REAL = REPO / "data" / "real"


def test_fit_of_a_real_record_runs_and_draws_the_record_with_its_events(tmp_path):
    """The shipped real stick-slip record goes through ``janssen fit``'s path (reduce,
    fit, figures): the figures include the record with the detected events."""
    from janssen.inference.figures import fit_figures
    from janssen.models.constants import PAPER

    path = REAL / "spring_slider_k168_v1100.csv"
    (dataset,) = load_inputs([path])
    assert dataset.kind == "stickslip" and len(dataset.frame) >= 100, (
        f"{dataset.kind} with {len(dataset.frame)} rows from the real record")
    result = fit([dataset], engine="laplace", draws=200, chains=1, seed=1,
                 constants=PAPER.with_values(stiffness_N_m=168.0), predictive=True)
    written = {p.name for p in fit_figures(result, tmp_path)}
    figure = tmp_path / "trace_spring_slider_k168_v1100.png"
    assert figure.name in written, f"figures written: {sorted(written)}"
    assert figure.stat().st_size > 20_000, f"trace figure only {figure.stat().st_size} bytes"
