"""The trace simulator (models/trace.py) obeys the stick-slip physics it claims.

Proved here on noise-free records, where every sample can be checked exactly:
the loading slope is ``kV``; each slip happens where the load meets the
column strength ``S(t)`` (eq. (2)–(3)); ``F_min`` draws are the Gaussian they
are said to be; drift, start-up ramp, jitter and the steady regime do what
the docstring says; a seed reproduces a record. Runs in about a second.
"""

import numpy as np
import pytest
from janssen.models import PAPER, janssen_force, strength
from janssen.models.trace import TRUE_EVENT_COLUMNS, simulate_trace

K = 1.08
PHYSICS = dict(height_m=0.077, p_s0=K * 0.135, q_s=K * 0.018)
FORCE_MIN = 0.93 * janssen_force(0.077, p=K * 0.13)


def _sim(**changes):
    kw = dict(velocity_um_s=1.0, duration_s=600.0, sample_rate_hz=20.0, force_min_N=FORCE_MIN,
              noise_sd_N=0.0, seed=3, **PHYSICS)
    kw.update(changes)
    return simulate_trace(**kw)


def _load_rate(v_um_s):
    return PAPER.stiffness_N_m * v_um_s * 1e-6


def test_loading_slope_is_kV():
    sim = _sim(velocity_um_s=2.0)
    t, f = sim.trace["time_s"].to_numpy(), sim.trace["force_N"].to_numpy()
    ev = sim.events
    # Samples strictly inside the second cycle's loading phase lie on F_start + kV (t - t0).
    t0 = ev["t_slip_s"][0] + 0.005
    inside = (t > t0) & (t < ev["t_slip_s"][1])
    slope = np.polyfit(t[inside], f[inside], 1)[0]
    assert abs(slope / _load_rate(2.0) - 1) < 1e-9, f"slope {slope} vs kV {_load_rate(2.0)}"
    assert np.allclose(ev["loading_slope_N_s"], _load_rate(2.0))


def test_slips_where_load_meets_strength():
    sim = _sim(force_min_sd_N=0.03)
    ev = sim.events
    assert len(ev) >= 8, f"only {len(ev)} slips in 600 s at 1 um/s"
    s = strength(ev["t_stick_s"].to_numpy(), **PHYSICS)
    miss = np.max(np.abs(s / ev["force_max_N"] - 1))
    assert miss < 1e-9, f"F_max differs from S(t_stick) by {miss:.2e} relative"
    load = ev["force_start_N"] + _load_rate(1.0) * ev["t_stick_s"]
    assert np.allclose(load, ev["force_max_N"], rtol=1e-12), "F_max != F_start + kV t_stick"
    # Each cycle starts at the previous slip's F_min; amplitude is the drop.
    assert np.allclose(ev["force_start_N"][1:], ev["force_min_N"][:-1])
    assert np.allclose(ev["amplitude_N"], ev["force_max_N"] - ev["force_min_N"])
    # The sample just before each slip is below F_max by at most one step of loading.
    t, f = sim.trace["time_s"].to_numpy(), sim.trace["force_N"].to_numpy()
    before = np.searchsorted(t, ev["t_slip_s"].to_numpy(), side="right") - 1
    gap = ev["force_max_N"].to_numpy() - f[before]
    assert np.all((gap >= -1e-12) & (gap <= _load_rate(1.0) / 20 + 1e-12)), gap
    assert list(ev.columns) == TRUE_EVENT_COLUMNS


def test_force_min_draws_are_the_stated_gaussian():
    sim = _sim(duration_s=20000.0, sample_rate_hz=1.0, force_min_sd_N=0.03, seed=11)
    fmin = sim.events["force_start_N"].to_numpy()
    n = fmin.size
    mean_miss = abs(fmin.mean() - FORCE_MIN) / (0.03 / np.sqrt(n))
    assert mean_miss < 4, f"mean F_min off by {mean_miss:.1f} standard errors (n={n})"
    assert abs(fmin.std(ddof=1) / 0.03 - 1) < 4 / np.sqrt(2 * n), f"sd {fmin.std(ddof=1):.4f}"


def test_seed_reproduces_and_differs():
    a = _sim(noise_sd_N=0.003, force_min_sd_N=0.03, jitter=0.5, seed=5)
    b = _sim(noise_sd_N=0.003, force_min_sd_N=0.03, jitter=0.5, seed=5)
    c = _sim(noise_sd_N=0.003, force_min_sd_N=0.03, jitter=0.5, seed=6)
    assert a.trace.equals(b.trace) and a.events.equals(b.events)
    assert not np.allclose(a.trace["force_N"], c.trace["force_N"])


def test_noise_drift_startup_and_jitter():
    clean = _sim(drift_N_per_s=1e-4, startup_s=40.0)
    t, f = clean.trace["time_s"].to_numpy(), clean.trace["force_N"].to_numpy()
    assert f[0] == 0.0, "start-up ramp starts from 0 N"
    first = clean.events.iloc[0]
    assert first["t_slip_s"] == 40.0 and np.isnan(first["t_stick_s"])
    # Drift: the record minus the drift is back on the driftless record.
    nodrift = _sim(startup_s=40.0)
    assert np.allclose(f - 1e-4 * t, nodrift.trace["force_N"], atol=1e-12)
    noisy = _sim(startup_s=40.0, noise_sd_N=0.003)
    resid = noisy.trace["force_N"] - nodrift.trace["force_N"]
    assert abs(resid.std() / 0.003 - 1) < 0.05, f"noise sd {resid.std():.5f}"
    jit = _sim(jitter=0.9)
    dt = np.diff(jit.trace["time_s"])
    assert dt.min() > 0 and dt.max() < 2 / 20 and dt.std() > 0.01 / 20


def test_steady_above_transition():
    sim = _sim(velocity_um_s=50.0, steady_force_N=7.3, noise_sd_N=0.003, duration_s=60.0)
    assert sim.regime == "steady" and sim.events.empty
    f = sim.trace["force_N"]
    assert abs(f.mean() - 7.3) < 4 * 0.003 / np.sqrt(f.size), f"mean {f.mean():.5f}"
    with pytest.raises(ValueError, match="steady_force_N"):
        _sim(velocity_um_s=50.0)


def test_record_keeps_only_completed_slips():
    sim = _sim(duration_s=300.0)
    end = sim.trace["time_s"].iloc[-1]
    assert (sim.events["t_slip_s"] + 0.005 <= end).all()
    assert sim.trace["force_N"].iloc[-1] < sim.events["force_max_N"].max()
