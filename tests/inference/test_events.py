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
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference.despike import running_median
from janssen.inference.events import EVENT_COLUMNS, find_events, summary_table
from janssen.inference.reading import WRITTEN_COLUMNS, read_table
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


def test_the_events_table_reads_back_as_a_stick_slip_file(trace_csv, tmp_path):
    """What ``janssen events`` writes, ``janssen fit`` reads: its per-cycle columns
    that no kind uses are ignored, not refused as near misses of a known name
    (``force_start_N`` is close to ``force_sd_N``)."""
    path, sim = trace_csv
    out = tmp_path / "EVENTS.csv"
    assert _run(path, "-o", out).returncode == 0
    table = read_table(out)
    assert table.spec.kind == "stickslip", table.spec.kind
    unused = set(EVENT_COLUMNS) - set(table.spec.columns)
    # the reader's list is a copy of these names: the two must not drift apart
    assert unused == WRITTEN_COLUMNS, unused ^ WRITTEN_COLUMNS
    assert set(table.ignored) == unused, table.ignored
    assert len(table.frame) == len(sim.events) - 1
    np.testing.assert_allclose(table.frame["force_max_N"], pd.read_csv(out)["force_max_N"])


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
    assert payload["load_rate_N_s"] == pytest.approx(40000 * 1.0e-6, rel=1e-12)   # k V
    assert payload["notes"] == [], payload["notes"]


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
    "too few samples": ("time_s,force_N,velocity_um_s\n0,1,1\n0.1,1,1\n", "no usable data"),
    "velocity not positive": ("time_s,force_N\n" + GOOD_ROWS, "velocity must be positive"),
    "near-miss column": ("time_s,force_n\n0,1\n", "column 'force_n': unknown column; did you "
                         "mean 'force_N'"),
    "wrong delimiter": ("time_s|force_N\n0|1\n", "wrong delimiter"),
    # a probe that reads the push as negative: a slip is then a rise, which the
    # detector would take for loading (found on the real record negated: 109
    # "slips" and a verdict of 2.37 kV)
    "negative force": ("time_s,force_N,velocity_um_s\n"
                       + "".join(f"{i * 0.1:.1f},{-1 - 0.01 * i},1\n" for i in range(20)),
                       "force_N is negative on three quarters of the samples"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_cli_bad_input(case, tmp_path):
    text, expected = BAD_INPUTS[case]
    path = tmp_path / "in.csv"
    if text is not None:
        _write(path, text)
    out = tmp_path / "EVENTS.csv"
    options = ["--velocity-um-s", "-1"] if case == "velocity not positive" else []
    proc = _run(path, "-o", out, *options)
    assert proc.returncode == 2, f"{case}: exit {proc.returncode}, stderr {proc.stderr!r}"
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], f"{case}: stderr {proc.stderr!r}"
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".EVENTS*")), f"{case}: output written"


# ------------------------------------------------ stress cases of real records, synthetic
#
# A piecewise-linear sawtooth built here (known truth, fixed seed): loading at kV for
# each stick time, a slip falling linearly over ``slip_samples`` samples, then the
# artefacts real records have. V = 20 um/s at 1 kHz: kV = 0.8 N/s, 0.8 mN a sample.

RATE = PAPER.stiffness_N_m * 20e-6   # kV [N/s]
DT = 1e-3


def _sawtooth(drops, *, stick_s=0.6, slip_samples=1, noise=0.003, seed=0, ring=0.0,
              ring_period_s=0.02, ring_decay_s=0.015, base=7.0):
    """Record with the given slip drops [N]; returns (t, f, true onsets [s], true ends [s])."""
    rng = np.random.default_rng(seed)
    knots_t, knots_f, onsets, ends = [0.0], [base], [], []
    for drop in drops:
        t_on = knots_t[-1] + stick_s
        f_on = knots_f[-1] + RATE * stick_s
        t_end = t_on + slip_samples * DT
        knots_t += [t_on, t_end]
        knots_f += [f_on, f_on - drop]
        onsets.append(t_on)
        ends.append(t_end)
    knots_t.append(knots_t[-1] + stick_s)
    knots_f.append(knots_f[-1] + RATE * stick_s)
    t = np.arange(0.0, knots_t[-1], DT)
    f = np.interp(t, knots_t, knots_f)
    for t_end, drop in zip(ends, drops, strict=True):   # damped ringing, first swing down
        after = t >= t_end
        tau = t[after] - t_end
        f[after] -= ring * drop * np.exp(-tau / ring_decay_s) * np.cos(
            2 * np.pi * tau / ring_period_s)
    return t, f + noise * rng.normal(size=t.size), np.array(onsets), np.array(ends)


def _spikes(f, rng, count, amplitude):
    """Add ``count`` spikes of 1-3 samples and either sign, anywhere (also inside slips).

    Spikes are placed at random, so some are closer than the 7 samples the running
    median spans (two spikes can then beat the median: the persistence check must
    catch them).
    """
    f = f.copy()
    starts = np.sort(rng.choice(f.size // 7 - 1, size=count, replace=False)) * 7
    for start in starts + rng.integers(0, 4, size=count):
        width = int(rng.integers(1, 4))
        f[start:start + width] += rng.choice([-1.0, 1.0]) * amplitude
    return f


def _onset_tol(noise, fall_per_sample):
    """The onset is where the despiked force has fallen 2 noise-step sds (2√2 noise) below
    its peak: that many samples into a slip falling at ``fall_per_sample`` [N], plus two
    samples for the noise of the peak and the crossing."""
    return (np.ceil(2 * np.sqrt(2) * noise / fall_per_sample) + 2) * DT


def _onset_errors(result, onsets, *, tol_s):
    """Every found slip time is within tol_s after a true onset (and one per true slip)."""
    found = result.events["t_slip_s"].to_numpy()
    true = onsets[1:]   # the first slip only starts the first cycle
    assert found.size == true.size, f"{found.size} events found, {true.size} true cycles"
    miss = found - true
    assert np.all((miss >= -DT - 1e-9) & (miss <= tol_s)), (
        f"slip times off by {miss.min() * 1e3:+.1f} to {miss.max() * 1e3:+.1f} ms "
        f"(allowed -1 to +{tol_s * 1e3:.1f} ms)")


def test_spikes_of_both_signs_neither_make_nor_break_slips():
    drops = np.full(12, 0.4)
    t, f, onsets, _ = _sawtooth(drops, slip_samples=60)
    rng = np.random.default_rng(3)
    # About 8 spikes a cycle (the real records have 2-4), 50 noise sds, a third of a slip.
    spiked = _spikes(f, rng, count=100, amplitude=0.15)
    result = find_events(t, spiked, velocity_um_s=20.0)
    assert result.summary["n_slips"] == drops.size, (
        f"{result.summary['n_slips']} slips with spikes, {drops.size} true")
    # Onset: the despiked force has fallen 2 noise scales at 0.4/60 N a sample.
    _onset_errors(result, onsets, tol_s=_onset_tol(0.003, 0.4 / 60))
    slope = result.summary["loading_slope_median_N_s"]
    assert abs(slope / RATE - 1) < 0.02, f"loading slope {slope / RATE - 1:+.2%} off kV"


def test_slow_slip_of_200_samples_is_one_slip_not_a_gap():
    drops = np.full(10, 0.5)
    t, f, onsets, ends = _sawtooth(drops, slip_samples=200)
    result = find_events(t, f, velocity_um_s=20.0)
    s = result.summary
    assert s["n_slips"] == drops.size and s["n_dropped"] == 0, (
        f"{s['n_slips']} slips ({s['n_dropped']} dropped) for {drops.size} slips of 200 samples")
    _onset_errors(result, onsets, tol_s=_onset_tol(0.003, 0.5 / 200))
    assert abs(s["slip_duration_median_s"] - 0.2) < 0.01, (
        f"slip duration {s['slip_duration_median_s'] * 1e3:.0f} ms, true 200 ms")


def test_ringing_after_a_slip_is_not_another_slip():
    """Ringing of 10 % of the drop: its rebound (~16 % of the drop, 64 mN) is 15 times
    the noise threshold's worth of a slip, yet no slip is added."""
    drops = np.full(10, 0.4)
    t, f, onsets, _ = _sawtooth(drops, slip_samples=20, ring=0.1)
    result = find_events(t, f, velocity_um_s=20.0)
    assert result.summary["n_slips"] == drops.size, (
        f"{result.summary['n_slips']} slips with ringing, {drops.size} true")
    _onset_errors(result, onsets, tol_s=_onset_tol(0.003, 0.4 / 20))


def test_quantised_spiky_slow_record():
    """1 mN counts (noise below a count), spikes and 100-sample slips together."""
    drops = np.full(10, 0.3)
    t, f, onsets, _ = _sawtooth(drops, slip_samples=100, noise=0.0003)
    f = _spikes(np.round(f / 1e-3) * 1e-3, np.random.default_rng(5), count=100,
                amplitude=0.02)
    result = find_events(t, f, velocity_um_s=20.0)
    assert result.summary["n_slips"] == drops.size, (
        f"{result.summary['n_slips']} slips in a quantised record, {drops.size} true")
    _onset_errors(result, onsets, tol_s=_onset_tol(1e-3, 0.3 / 100))


def test_unequal_slips_small_ones_well_above_noise_kept():
    """Drops of 60 mN (14 noise-step sds) between drops of 0.45 N: all are slips."""
    drops = np.tile([0.45, 0.06], 6)
    t, f, onsets, _ = _sawtooth(drops, slip_samples=30)
    result = find_events(t, f, velocity_um_s=20.0)
    assert result.summary["n_slips"] == drops.size, (
        f"{result.summary['n_slips']} slips, {drops.size} true (small ones lost?)")
    _onset_errors(result, onsets, tol_s=_onset_tol(0.003, 0.06 / 30))
    small = result.events["amplitude_N"].to_numpy()[::2]   # events start at slip 2
    assert np.all(np.abs(small - 0.06) < 0.02), f"small amplitudes {small} N, true 0.06 N"


def test_only_time_stamp_gaps_are_gaps():
    """A gap in a loading phase loses nothing; a gap across a slip drops its two cycles;
    slow slips elsewhere are not gaps."""
    drops = np.full(10, 0.5)
    t, f, onsets, ends = _sawtooth(drops, slip_samples=150)
    keep = ~(((t > onsets[3] + 0.1) & (t < onsets[3] + 0.4))     # in a loading phase
             | ((t > onsets[6] - 0.05) & (t < ends[6] + 0.05)))  # across slip 6
    result = find_events(t[keep], f[keep], velocity_um_s=20.0)
    s = result.summary
    assert s["n_slips"] == drops.size, f"{s['n_slips']} slips, {drops.size} true"
    assert s["n_dropped"] == 2, f"n_dropped = {s['n_dropped']}, expected 2 (slip 6 unseen)"
    assert result.n_events == drops.size - 1 - 2


# ------------------------------------------------------------------ the real records

REAL = REPO / "data" / "real"
K168, K1002, V_REAL = 168.0, 1002.0, 1100.0


def _real(name, k):
    record = pd.read_csv(REAL / name)
    return find_events(record["time_s"], record["force_N"], velocity_um_s=V_REAL,
                       constants=PAPER.with_values(stiffness_N_m=k))


def test_real_stick_slip_record_matches_the_reference_catalogue():
    """Against the independent catalogue (data/real/README.md: Gaussian smoothing and the
    sign of dF/dt, checked by eye): the count of complete cycles within 10 %, each
    found slip inside a catalogue slip, the loading slope within 15 % of kV."""
    result = _real("spring_slider_k168_v1100.csv", K168)
    reference = pd.read_csv(REAL / "spring_slider_k168_v1100_reference_slips.csv")
    n_ref = len(reference) - 1
    n = result.n_events
    assert abs(n / n_ref - 1) <= 0.10, (
        f"{n} complete cycles, reference {n_ref} ({n / n_ref - 1:+.1%})")
    found = result.events["t_slip_s"].to_numpy()
    start, end = reference["t_start_s"].to_numpy(), reference["t_end_s"].to_numpy()
    inside = (found[:, None] >= start[None, :] - 0.005) & (found[:, None] <= end[None, :])
    assert inside.any(axis=1).all(), (
        f"slips at {found[~inside.any(axis=1)]} s are in no catalogue slip")
    assert inside.sum(axis=0).max() == 1, "two found slips in one catalogue slip"
    rate = K168 * V_REAL * 1e-6
    slope = result.summary["loading_slope_median_N_s"]
    assert abs(slope / rate - 1) <= 0.15, f"loading slope {slope / rate - 1:+.1%} off kV"
    assert result.summary["clean_stick_slip"] is True, result.summary["verdict"]


@pytest.mark.parametrize("slower", [4, 30])
def test_the_detector_carries_over_to_a_slower_drive(slower):
    """The constants are in samples and noise units, so a record of the same slips at a
    drive ``slower`` times slower (more samples a cycle, its own noise, one-sample
    spikes and quantisation) gives the same slips: made from the real record (median of
    7 to remove its spikes, interpolated onto a grid ``slower`` times denser, 0.15 mN
    white noise, 0.4 % spikes of 2–10 mN of either sign, 0.18 mN steps), times and V
    rescaled alike. The truth is the catalogue's count, as for the record itself."""
    record = pd.read_csv(REAL / "spring_slider_k168_v1100.csv")
    t, f = record["time_s"].to_numpy(), record["force_N"].to_numpy()
    rng = np.random.default_rng(slower)
    fine = np.arange(0.0, t[-1], (t[1] - t[0]) / slower)
    force = np.interp(fine, t, running_median(f, 3)) + rng.normal(0, 1.5e-4, fine.size)
    spikes = rng.random(fine.size) < 0.004
    force[spikes] += rng.choice([-1, 1], spikes.sum()) * rng.uniform(2e-3, 1e-2, spikes.sum())
    force = np.round(force / 1.8e-4) * 1.8e-4
    result = find_events(fine * slower, force, velocity_um_s=V_REAL / slower,
                         constants=PAPER.with_values(stiffness_N_m=K168))
    n_ref = len(pd.read_csv(REAL / "spring_slider_k168_v1100_reference_slips.csv")) - 1
    n = result.n_events
    assert abs(n / n_ref - 1) <= 0.10, (
        f"{n} complete cycles at a {slower}x slower drive, reference {n_ref} "
        f"({n / n_ref - 1:+.1%})")
    assert result.summary["clean_stick_slip"] is True, result.summary["verdict"]


def test_real_near_inertial_record_is_not_called_clean_stick_slip():
    result = _real("spring_slider_k1002_v1100.csv", K1002)
    s = result.summary
    assert s["clean_stick_slip"] is False, s["verdict"]
    assert "not clean stick-slip" in s["verdict"], s["verdict"]
    assert s["stiffness_eff_N_m"] < 0.85 * K1002, (
        f"effective stiffness {s['stiffness_eff_N_m']:.0f} N/m, k = {K1002:g} N/m")


def test_cli_real_record_with_stiffness(tmp_path):
    out = tmp_path / "e.csv"
    proc = _run(REAL / "spring_slider_k1002_v1100.csv", "-o", out, "--stiffness-N-m", K1002,
                "--json")
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert payload["stiffness_probe_N_m"] == K1002 and payload["clean_stick_slip"] is False
    assert payload["constants"]["stiffness_N_m"] == K1002
    proc = _run(REAL / "spring_slider_k168_v1100.csv", "-o", out, "--stiffness-N-m", K168)
    assert proc.returncode == 0, proc.stderr
    assert "clean stick-slip" in proc.stdout and "probe k = 168 N/m" in proc.stdout, proc.stdout
    proc = _run(REAL / "spring_slider_k168_v1100.csv", "-o", tmp_path / "x.csv",
                "--stiffness-N-m", -1)
    assert proc.returncode == 2 and "--stiffness-N-m" in proc.stderr, proc.stderr
    assert not (tmp_path / "x.csv").exists()


def test_the_real_records_events_fit_as_its_trace_does(tmp_path):
    """EVENTS.csv numbers its cycles (``cycle``), so that a fit of the table links
    consecutive cycles as a fit of the trace does: the slider's AR(1) scatter is held
    for both, on the same pairs of rows. Without the numbers the table's fit had no
    AR(1) term and its residuals a lag-1 r of 0.65 ("model misfit")."""
    from janssen.inference.fitting import load_inputs
    from janssen.models.scenes import held_parameters, previous_cycle

    out = tmp_path / "e.csv"
    assert _run(REAL / "spring_slider_k168_v1100.csv", "-o", out,
                "--stiffness-N-m", K168).returncode == 0
    setup = {"normal_load_N": 0.3, "stiffness_N_m": K168}
    (events,) = load_inputs([out], setup=setup)
    (trace,) = load_inputs([REAL / "spring_slider_k168_v1100.csv"], setup=setup)
    assert "cycle" not in events.ignored, events.ignored
    for ds in (events, trace):
        assert "rho_slider_stickslip" in held_parameters([ds]), ds.path
    links = previous_cycle(events.frame)
    assert np.array_equal(links, previous_cycle(trace.frame)), "different AR(1) links"
    assert (links >= 0).sum() == len(links) - 1, f"{(links >= 0).sum()} links, {len(links)} rows"


def test_a_cycle_number_must_be_a_whole_number(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("velocity_um_s,force_max_N,force_min_N,cycle\n1,7.0,6.9,0\n1,7.1,6.9,1.5\n")
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "fit", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "cycle 1.5 is not a whole number" in proc.stderr, \
        proc.stderr


# ------------------------------------------------------- a record without a velocity

def _without_velocity(tmp_path, source):
    """``source`` (a record with a velocity_um_s column) written without it."""
    record = pd.read_csv(source)
    path = tmp_path / f"{source.stem}_no_velocity.csv"
    record.drop(columns="velocity_um_s").to_csv(path, index=False)
    return path


def test_events_found_without_a_velocity_and_what_needs_it_not_available(tmp_path):
    """The slips, stick times, F_max, F_min and drops of a record do not depend on V:
    without it they are those of the run with V; kV, the effective stiffness and the
    verdict are n/a, with one note line naming --velocity-um-s."""
    source = REAL / "spring_slider_k168_v1100.csv"
    bare = _without_velocity(tmp_path, source)
    with_v, without_v = tmp_path / "with.csv", tmp_path / "without.csv"
    proc = _run(source, "-o", with_v, "--stiffness-N-m", K168)
    assert proc.returncode == 0, proc.stderr
    proc = _run(bare, "-o", without_v, "--stiffness-N-m", K168)
    assert proc.returncode == 0, proc.stderr
    events, reference = pd.read_csv(without_v), pd.read_csv(with_v)
    assert "velocity_um_s" not in events, list(events.columns)
    pd.testing.assert_frame_equal(events, reference.drop(columns="velocity_um_s"))
    notes = [line for line in proc.stdout.splitlines() if "note" in line]
    assert len(notes) == 1 and "--velocity-um-s" in notes[0], proc.stdout
    assert "effective stiffness: n/a" in proc.stdout and "clean stick-slip" not in proc.stdout
    proc = _run(bare, "-o", without_v, "--json")
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert payload["n_events"] == len(reference)
    for key in ("velocity_um_s", "load_rate_N_s", "stiffness_eff_N_m", "clean_stick_slip"):
        assert payload[key] is None, f"{key} = {payload[key]} without a velocity"
    assert len(payload["notes"]) == 1 and "--velocity-um-s" in payload["notes"][0]
    # --velocity-um-s gives back what the column gave
    proc = _run(bare, "-o", without_v, "--stiffness-N-m", K168, "--velocity-um-s", V_REAL)
    assert proc.returncode == 0 and "clean stick-slip" in proc.stdout, proc.stdout
    pd.testing.assert_frame_equal(pd.read_csv(without_v), reference)


def test_steady_record_without_a_velocity(tmp_path):
    source = REAL.parent / "traces" / "trace_50um_s.csv"
    out = tmp_path / "steady.csv"
    proc = _run(_without_velocity(tmp_path, source), "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "steady sliding (no velocity given)" in proc.stdout, proc.stdout
    assert list(pd.read_csv(out).columns) == ["force_N", "force_sd_N", "height_mm"]


def test_fit_of_a_record_without_a_velocity_is_one_line_naming_the_column(tmp_path, capsys):
    from janssen.inference.cli import main

    bare = _without_velocity(tmp_path, REAL / "spring_slider_k168_v1100.csv")
    for extra in ([], ["--set", "normal_load_N=0.30117", "--set", "stiffness_N_m=168"]):
        status = main(["fit", str(bare), *extra])
        lines = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(lines) == 1, (status, lines)
        assert "velocity_um_s" in lines[0] and "--velocity-um-s" in lines[0], lines[0]
        assert "--set velocity_um_s=V" in lines[0], lines[0]


@pytest.mark.parametrize("source, setup", [
    (REAL / "spring_slider_k168_v1100.csv", {"normal_load_N": 0.30117, "stiffness_N_m": K168}),
    (REAL.parent / "traces" / "trace_50um_s.csv", {}),  # a column's steady record
])
def test_set_velocity_gives_a_record_without_the_column_its_velocity(tmp_path, source, setup):
    """``--set velocity_um_s=V`` (fit, check) stands for the column: the same rows."""
    from janssen.inference.fitting import declared_setup, load_inputs

    velocity = float(pd.read_csv(source)["velocity_um_s"].iloc[0])
    texts = [f"{k}={v}" for k, v in setup.items()]
    given = declared_setup([*texts, f"velocity_um_s={velocity}"])
    assert given == {**setup, "velocity_um_s": velocity}, given
    (bare,) = load_inputs([_without_velocity(tmp_path, source)], setup=given)
    (reference,) = load_inputs([source], setup=declared_setup(texts))
    assert bare.kind == reference.kind, (bare.kind, reference.kind)
    pd.testing.assert_frame_equal(bare.frame, reference.frame)


def test_set_velocity_is_refused_where_it_means_nothing_or_contradicts(tmp_path, capsys):
    from janssen.inference.cli import main

    source = REAL / "spring_slider_k168_v1100.csv"
    spring = ["--set", "normal_load_N=0.30117", "--set", "stiffness_N_m=168"]
    cases = [
        (["fit", str(source), *spring, "--set", "velocity_um_s=1000"], "contradicts"),
        (["check", str(REPO / "data" / "column_velocity_rh.csv"), "--set", "velocity_um_s=3"],
         "none of the files is a record"),
        (["gap", str(REPO / "data" / "column_velocity_rh.csv"),
          str(REPO / "data" / "slider_rh40.csv"), "--set", "velocity_um_s=3"], "unknown name"),
    ]
    for argv, message in cases:
        status = main(argv)
        lines = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(lines) == 1, (argv[0], status, lines)
        assert message in lines[0], (argv[0], lines[0])


@pytest.mark.parametrize("every", [2, 4])   # 1 kHz and 500 Hz
def test_the_loading_slope_does_not_depend_on_the_sampling_rate(every):
    """The k = 168 record (2 kHz) thinned to every 2nd and 4th sample: the median loading
    slope stays within 2 of its own sd (that of a median, 1.2533 s/√n, here ~0.003 N/s)
    of the full record's, and the record keeps its cycles (within 10 % of the
    catalogue). When a slip's onset and end were the last and first samples within
    2·scale of its extremes, the band (set by the steps' MAD: one count at 2 kHz, two
    at 1 and 0.5 kHz on this quantised record) took in part of each fall: 0.1973,
    0.1907, 0.1881 N/s (3 sd apart at 500 Hz)."""
    record = pd.read_csv(REAL / "spring_slider_k168_v1100.csv")
    constants = PAPER.with_values(stiffness_N_m=K168)
    full = find_events(record["time_s"], record["force_N"], velocity_um_s=V_REAL,
                       constants=constants)
    thin = find_events(record["time_s"].to_numpy()[::every],
                       record["force_N"].to_numpy()[::every], velocity_um_s=V_REAL,
                       constants=constants)
    slopes = thin.events["loading_slope_N_s"].to_numpy()
    sd = 1.2533 * slopes.std(ddof=1) / math.sqrt(slopes.size)
    a = full.summary["loading_slope_median_N_s"]
    b = thin.summary["loading_slope_median_N_s"]
    assert abs(b - a) <= 2 * sd, (f"median slope {b:.4f} N/s at 1/{every} of the rate against "
                                  f"{a:.4f} N/s ({(b - a) / sd:+.1f} sd of {sd:.4f})")
    n_ref = len(pd.read_csv(REAL / "spring_slider_k168_v1100_reference_slips.csv")) - 1
    assert abs(thin.n_events / n_ref - 1) <= 0.10, (thin.n_events, n_ref)
