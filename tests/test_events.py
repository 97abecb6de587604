"""Slip detection (inference/events.py) recovers the simulator's true events.

Each test simulates a record with :func:`janssen.models.trace.simulate_trace`
(known truth, fixed seed), runs :func:`find_events` and compares event by
event with the true slips, with the hard cases of real records: noise of a
few mN, drift, missing samples and gaps, irregular sampling, a start-up
transient, a record ending mid-stick, spikes, slips sampled in several steps.
Tolerances follow from the sampling: a slip time is good to a sampling
interval ``dt``; ``F_max``/``F_min`` are local extremes of noisy samples near
the drop, good to ``4σ + kV·(edge_samples + 1)·dt``. The last tests run
``janssen events`` end to end in subprocesses. About 10 s in all.
"""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from janssen.inference.events import EVENT_COLUMNS, find_events, summary_table
from janssen.models import PAPER, janssen_force
from janssen.models.trace import simulate_trace

K = 1.08
PHYSICS = dict(height_m=0.077, p_s0=K * 0.135, q_s=K * 0.018)
FORCE_MIN = 0.93 * janssen_force(0.077, p=K * 0.13)
EDGE = 3  # edge_samples default of find_events


def _sim(**changes):
    kw = dict(velocity_um_s=1.0, duration_s=1000.0, sample_rate_hz=20.0, force_min_N=FORCE_MIN,
              force_min_sd_N=0.03, noise_sd_N=0.003, seed=7, **PHYSICS)
    kw.update(changes)
    return simulate_trace(**kw), kw


def _match(found, truth, tol_s):
    """Pair each found event with the true slip nearest in time (must be within tol_s)."""
    t_true = truth["t_slip_s"].to_numpy()
    t_found = found["t_slip_s"].to_numpy()
    nearest = np.abs(t_found[:, None] - t_true[None, :]).argmin(axis=1)
    miss = np.abs(t_found - t_true[nearest])
    assert np.all(miss <= tol_s), (
        f"found slips {t_found[miss > tol_s]} s are {miss.max():.3g} s from any true slip "
        f"(tolerance {tol_s:.3g} s)")
    assert len(set(nearest)) == len(nearest), "two found events matched one true slip"
    return truth.iloc[nearest].reset_index(drop=True)


def _check_recovery(result, sim, kw, *, dt_max, expect_all=True, label=""):
    """Events match the truth (excluding the first slip of the record) to stated tolerances."""
    v, noise = kw["velocity_um_s"], kw["noise_sd_N"]
    drift = kw.get("drift_N_per_s", 0.0)
    rate = PAPER.stiffness_N_m * v * 1e-6
    truth = sim.events.iloc[1:].reset_index(drop=True)
    found = result.events
    assert result.regime == "stick-slip", f"{label}: regime {result.regime}"
    assert list(found.columns) == EVENT_COLUMNS
    if expect_all:
        assert len(found) == len(truth), (
            f"{label}: {len(found)} events found, {len(truth)} true complete cycles")
    true = _match(found, truth, tol_s=dt_max + 1e-9)
    # The record carries the drift: compare with the drifted truth.
    f_tol = 4 * noise + rate * (EDGE + 1) * dt_max + 1e-9
    for column in ("force_max_N", "force_min_N", "force_start_N"):
        t_at = true["t_slip_s"] - (true["t_stick_s"] if column == "force_start_N" else 0)
        expected = true[column] + drift * t_at
        miss = np.abs(found[column] - expected)
        assert miss.max() <= f_tol, (
            f"{label}: {column} off by up to {miss.max() * 1e3:.2f} mN > {f_tol * 1e3:.2f} mN")
    miss = np.abs(found["t_stick_s"] - true["t_stick_s"])
    assert miss.max() <= 2 * dt_max + 0.006, (
        f"{label}: t_stick off by up to {miss.max():.3f} s > {2 * dt_max + 0.006:.3f} s")
    slope_miss = np.abs(found["loading_slope_N_s"] / (rate + drift) - 1)
    assert slope_miss.max() < 0.02, f"{label}: loading slope off by {slope_miss.max():.2%}"
    return true


def test_clean_record_recovered_exactly():
    sim, kw = _sim(noise_sd_N=0.0)
    result = find_events(sim.trace["time_s"], sim.trace["force_N"], velocity_um_s=1.0)
    _check_recovery(result, sim, kw, dt_max=0.05, label="noise-free")
    assert result.summary["n_slips"] == len(sim.events)
    k = result.summary["stiffness_eff_N_m"]
    assert abs(k / PAPER.stiffness_N_m - 1) < 1e-6, f"effective stiffness {k} N/m"


HARD_CASES = {
    "noise 5 mN": dict(noise_sd_N=0.005),
    "drift": dict(drift_N_per_s=2e-4),
    "irregular sampling": dict(jitter=0.8),
    "start-up transient": dict(startup_s=60.0, startup_peak_N=9.5),
    "ends mid-stick": dict(duration_s=1000.0 + 5.0),   # 35 s into a 54 s stick
    "slow driving 0.1 um/s": dict(velocity_um_s=0.1, duration_s=6000.0, sample_rate_hz=5.0),
    "near transition, slips over several samples": dict(
        velocity_um_s=20.0, duration_s=20.0, sample_rate_hz=1000.0, slip_duration_s=0.008),
}


@pytest.mark.parametrize("case", list(HARD_CASES))
def test_hard_cases(case):
    sim, kw = _sim(**HARD_CASES[case])
    result = find_events(sim.trace["time_s"], sim.trace["force_N"],
                         velocity_um_s=kw["velocity_um_s"])
    dt = 1 / kw["sample_rate_hz"] * (1 + kw.get("jitter", 0.0))
    _check_recovery(result, sim, kw, dt_max=dt, label=case)
    noise = result.summary["noise_sd_N"]
    assert abs(noise / kw["noise_sd_N"] - 1) < 0.1, f"{case}: noise estimate {noise * 1e3:.2f} mN"


def test_missing_samples_and_gaps():
    sim, kw = _sim(duration_s=1500.0)
    trace = sim.trace.copy()
    rng = np.random.default_rng(1)
    trace.loc[rng.random(len(trace)) < 0.02, "force_N"] = np.nan      # scattered NaN rows
    t = trace["time_s"]
    slips = sim.events["t_slip_s"].to_numpy()
    in_loading = (slips[4] + 10 < t) & (t < slips[4] + 30)             # 20 s gap, no slip in it
    through_slip = (slips[8] - 2 < t) & (t < slips[8] + 3)             # gap across slip 8
    trace = trace[~(in_loading | through_slip)]
    result = find_events(trace["time_s"], trace["force_N"], velocity_um_s=1.0)
    # Slip 8 is seen (it separates cycles) but not observed: its row and the next drop out.
    assert result.summary["n_slips"] == len(sim.events), "a slip was missed or invented"
    assert result.summary["n_dropped"] == 2, f"n_dropped = {result.summary['n_dropped']}"
    true = _check_recovery(result, sim, kw, dt_max=3 / 20, expect_all=False, label="missing")
    assert set(np.round(true["t_slip_s"], 6)).isdisjoint(np.round(slips[8:10], 6))


@pytest.mark.parametrize("after_s, reported", [(0.002, False), (0.1, False), (0.2, False),
                                               (1.0, True)])
def test_record_ending_in_or_just_after_a_slip(after_s, reported):
    """A slip whose drop or following level is cut off by the end is not an event."""
    sim, _ = _sim()
    last = sim.events["t_slip_s"].iloc[-1]
    trace = sim.trace[sim.trace["time_s"] <= last + after_s]
    result = find_events(trace["time_s"], trace["force_N"], velocity_um_s=1.0)
    expected = len(sim.events) - 1 - (0 if reported else 1)
    assert result.n_events == expected, (
        f"record ending {after_s} s after a slip: {result.n_events} events, expected {expected}")
    assert (result.events["t_slip_s"].max() > last - 0.1) == reported


def test_quantised_record():
    """A digital probe: 1 mN counts, noise below one count (the MAD of the steps is 0).

    With a slow drift the level steps down one count at a time: persistent
    drops that only the resolution guard keeps from being slips (39 false
    slips at 50 um/s without it).
    """
    for v, kw_v in ((1.0, {}), (50.0, dict(steady_force_N=7.378, duration_s=60.0))):
        sim, kw = _sim(velocity_um_s=v, noise_sd_N=0.0002, drift_N_per_s=-1e-4, **kw_v)
        counts = np.round(sim.trace["force_N"] / 1e-3) * 1e-3
        result = find_events(sim.trace["time_s"], counts, velocity_um_s=v)
        assert result.summary["n_slips"] == len(sim.events), (
            f"V={v}: {result.summary['n_slips']} slips in a quantised record, "
            f"{len(sim.events)} true")


def test_spikes_are_not_slips():
    sim, kw = _sim()
    trace = sim.trace.copy()
    slips = sim.events["t_slip_s"].to_numpy()
    for i, sign in ((3, +1), (5, -1), (7, +1)):     # mid-cycle single-sample spikes of 0.5 N
        row = int(np.searchsorted(trace["time_s"], slips[i] + 20))
        trace.loc[row, "force_N"] += sign * 0.5
    result = find_events(trace["time_s"], trace["force_N"], velocity_um_s=1.0)
    assert result.summary["n_slips"] == len(sim.events), (
        f"{result.summary['n_slips']} slips found, {len(sim.events)} true")


def test_steady_record_recognised():
    sim, kw = _sim(velocity_um_s=50.0, steady_force_N=7.378, duration_s=120.0,
                   sample_rate_hz=100.0, startup_s=5.0)
    result = find_events(sim.trace["time_s"], sim.trace["force_N"], velocity_um_s=50.0)
    s = result.summary
    assert result.regime == "steady" and result.events.empty and s["n_slips"] == 0
    n = len(sim.trace)
    miss = abs(s["steady_force_N"] - 7.378)
    assert miss < 5 * 0.003 / np.sqrt(n), f"steady force off by {miss * 1e3:.3f} mN"
    assert abs(s["steady_force_sd_N"] / 0.003 - 1) < 0.05, f"sd {s['steady_force_sd_N']}"
    assert 4.9 <= s["steady_start_s"] <= 5.1, f"start-up excluded up to {s['steady_start_s']} s"


def test_summary_is_per_velocity():
    results = []
    for v, duration in ((2.0, 500.0), (1.0, 800.0)):
        sim, _ = _sim(velocity_um_s=v, duration_s=duration)
        results.append(find_events(sim.trace["time_s"], sim.trace["force_N"], velocity_um_s=v))
    table = summary_table(results)
    assert list(table["velocity_um_s"]) == [1.0, 2.0]
    for key in ("n_events", "force_max_mean_N", "force_max_sd_N", "force_min_mean_N",
                "t_stick_mean_s", "amplitude_mean_N", "stiffness_eff_N_m"):
        assert key in table and table[key].notna().all(), key
    assert (table["force_max_mean_N"].diff().dropna() < 0).all(), "F_max falls with V"


def test_bad_arrays_rejected():
    with pytest.raises(ValueError, match="no usable data"):
        find_events([0, 1, np.nan], [1, 2, 3])
    with pytest.raises(ValueError, match="strictly increasing"):
        find_events(np.r_[np.arange(10.0), 5.0], np.ones(11))


# ------------------------------------------------------------ janssen events, end to end

JANSSEN = [sys.executable, "-m", "janssen.inference.cli", "events"]


def _run(*args):
    return subprocess.run([*JANSSEN, *map(str, args)], capture_output=True, text=True,
                          timeout=60)


@pytest.fixture(scope="module")
def trace_csv(tmp_path_factory):
    sim, _ = _sim(duration_s=500.0)
    path = tmp_path_factory.mktemp("trace") / "trace.csv"
    sim.trace.assign(velocity_um_s=1.0, height_mm=77.0).to_csv(path, index=False)
    return path, sim


def test_cli_summary_and_csv(trace_csv, tmp_path):
    path, sim = trace_csv
    out = tmp_path / "EVENTS.csv"
    proc = _run(path, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "stick-slip" in proc.stdout and "effective stiffness" in proc.stdout, proc.stdout
    table = pd.read_csv(out)
    assert len(table) == len(sim.events) - 1
    assert {"velocity_um_s", "height_mm", *EVENT_COLUMNS} <= set(table.columns)


def test_cli_json_and_velocity_option(trace_csv, tmp_path):
    path, sim = trace_csv
    bare = tmp_path / "bare.csv"
    # BOM, CRLF and spaces around fields are fine; V comes from the option.
    text = sim.trace.to_csv(index=False, lineterminator="\r\n").replace(",", " , ")
    bare.write_bytes(b"\xef\xbb\xbf" + text.encode())
    proc = _run(bare, "-o", tmp_path / "e.csv", "--velocity-um-s", 1.0, "--json")
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert payload["regime"] == "stick-slip" and payload["n_events"] == len(sim.events) - 1
    assert abs(payload["stiffness_eff_N_m"] / 40000 - 1) < 0.01


def _write(path, text):
    path.write_text(text)
    return path


GOOD_ROWS = "".join(f"{i * 0.1:.1f},{1 + 0.01 * i}\n" for i in range(20))
BAD_INPUTS = {
    "missing file": (None, "file not found"),
    "missing column": ("time_s,velocity_um_s\n0,1\n", "column 'force_N': missing column"),
    "non-numeric": ("time_s,force_N\n" + GOOD_ROWS + "2.0,abc\n", "row 22, column 'force_N'"),
    "time not increasing": ("time_s,force_N\n" + GOOD_ROWS + "1.0,1.5\n",
                            "row 22, column 'time_s': time_s not increasing"),
    "no velocity": ("time_s,force_N\n" + GOOD_ROWS, "no velocity"),
    "too few samples": ("time_s,force_N,velocity_um_s\n0,1,1\n0.1,1,1\n", "no usable data"),
    "near-miss column": ("time_s,force_n\n0,1\n", "column 'force_n': unknown column; did you "
                         "mean 'force_N'"),
    "wrong delimiter": ("time_s|force_N\n0|1\n", "wrong delimiter"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_cli_bad_input(case, tmp_path):
    text, expected = BAD_INPUTS[case]
    path = tmp_path / "in.csv"
    if text is not None:
        _write(path, text)
    out = tmp_path / "EVENTS.csv"
    proc = _run(path, "-o", out)
    assert proc.returncode == 2, f"{case}: exit {proc.returncode}, stderr {proc.stderr!r}"
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], f"{case}: stderr {proc.stderr!r}"
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".EVENTS*")), f"{case}: output written"
