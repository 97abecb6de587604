"""Regenerate the SIMULATED force-probe traces of this folder and their figure.

Run from the repository root::

    .venv/bin/python data/traces/make_traces.py

Writes ``trace_0p1um_s.csv``, ``trace_1um_s.csv``, ``trace_50um_s.csv`` (the
records, see README.md for the parameters) and ``trace_events.png`` (each
record with the events :func:`janssen.inference.events.find_events` detects).
Fixed seeds: the output is the same on every run.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from janssen.inference.events import find_events  # noqa: E402
from janssen.models import janssen_force, solve_stick_time  # noqa: E402
from janssen.models.trace import simulate_trace  # noqa: E402

HERE = Path(__file__).resolve().parent

K, MU_S0, BETA_S, MU_D = 1.08, 0.135, 0.018, 0.13
HEIGHT_M = 0.077
PHYSICS = dict(height_m=HEIGHT_M, p_s0=K * MU_S0, q_s=K * BETA_S)
#: F_min = 0.93 × the steady Janssen force with µd = 0.13.
FORCE_MIN_N = 0.93 * float(janssen_force(HEIGHT_M, p=K * MU_D))
#: µd at 50 µm/s, log-interpolated between the paper's 0.130 (16 µm/s) and 0.135 (100 µm/s).
MU_D_50 = 0.130 + 0.005 * np.log10(50 / 16) / np.log10(100 / 16)

TRACES = {
    "trace_0p1um_s.csv": dict(velocity_um_s=0.1, duration_s=8000.0, sample_rate_hz=5.0,
                              startup_s=300.0, drift_N_per_s=2e-6, seed=101),
    "trace_1um_s.csv": dict(velocity_um_s=1.0, duration_s=1200.0, sample_rate_hz=20.0,
                            seed=102),
    "trace_50um_s.csv": dict(velocity_um_s=50.0, duration_s=60.0, sample_rate_hz=100.0,
                             startup_s=0.5,
                             steady_force_N=float(janssen_force(HEIGHT_M, p=K * MU_D_50)),
                             seed=103),
}
COMMON = dict(force_min_N=FORCE_MIN_N, force_min_sd_N=0.03, noise_sd_N=0.003, **PHYSICS)


def transition_velocity_um_s(lo=1.0, hi=1000.0, steps=60):
    """Velocity above which a cycle started from F_min no longer sticks [µm/s] (bisection)."""
    for _ in range(steps):
        mid = np.sqrt(lo * hi)
        sol = solve_stick_time(velocity_um_s=mid, force_min_N=FORCE_MIN_N, **PHYSICS)
        lo, hi = (mid, hi) if int(sol.regime) == 0 else (lo, mid)
    return lo


def write_traces():
    """Simulate and write the CSV files; return {name: (trace DataFrame, velocity)}."""
    records = {}
    for name, kw in TRACES.items():
        sim = simulate_trace(**COMMON, **kw)
        frame = sim.trace.assign(velocity_um_s=kw["velocity_um_s"], height_mm=1e3 * HEIGHT_M)
        frame.to_csv(HERE / name, index=False, float_format="%.6g",
                     columns=["time_s", "force_N", "velocity_um_s", "height_mm"])
        records[name] = (frame, kw["velocity_um_s"], sim)
        print(f"{name}: {len(frame)} samples, {sim.regime}, {len(sim.events)} true slips")
    return records


def plot(records, path):
    """Each record with its detected F_max (▼) and F_min (▲), or steady mean ± sd."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True)
    panels = [("trace_1um_s.csv", None), ("trace_1um_s.csv", (300, 420)),
              ("trace_0p1um_s.csv", None), ("trace_50um_s.csv", None)]
    for ax, (name, zoom) in zip(axes.ravel(), panels, strict=True):
        frame, v, _ = records[name]
        t, f = frame["time_s"].to_numpy(), frame["force_N"].to_numpy()
        result = find_events(t, f, velocity_um_s=v)
        keep = slice(None) if zoom is None else (t >= zoom[0]) & (t <= zoom[1])
        ax.plot(t[keep], f[keep], lw=0.6, color="0.3", label="simulated record")
        s = result.summary
        if result.regime == "stick-slip":
            ev = result.events
            if zoom is not None:
                ev = ev[(ev["t_slip_s"] >= zoom[0]) & (ev["t_slip_s"] <= zoom[1])]
            t_min = ev["t_slip_s"] + 1.0 / (TRACES[name]["sample_rate_hz"])
            ax.plot(ev["t_slip_s"], ev["force_max_N"], "v", color="tab:red", ms=5,
                    label=r"$F_{max}$ (detected)")
            ax.plot(t_min, ev["force_min_N"], "^", color="tab:blue", ms=5,
                    label=r"$F_{min}$ (detected)")
            lo, hi = np.min(f[keep]), np.max(f[keep])
            ax.set_ylim(lo - 0.3 * (hi - lo), hi + 0.05 * (hi - lo))  # room for the legend
            title = (f"V = {v:g} µm/s: {s['n_events']} cycles, amplitude "
                     f"{s['amplitude_mean_N']:.3f} ± {s['amplitude_sd_N']:.3f} N, "
                     f"k_eff = {s['stiffness_eff_N_m']:.0f} N/m")
        else:
            mean, sd = s["steady_force_N"], s["steady_force_sd_N"]
            ax.axhspan(mean - sd, mean + sd, color="tab:green", alpha=0.3,
                       label=f"mean ± sd after {s['steady_start_s']:.2f} s")
            ax.set_ylim(mean - 8 * sd, mean + 8 * sd)
            title = f"V = {v:g} µm/s: steady sliding, F = {mean:.4f} ± {sd:.4f} N"
        if zoom is not None:
            title = f"zoom, V = {v:g} µm/s: slope kV = {s['loading_slope_median_N_s']:.4f} N/s"
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("force [N]")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("SIMULATED force-probe records (models/trace.py) and detected slip events "
                 "(inference/events.py)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    print(f"F_min = {FORCE_MIN_N:.4f} N; stick-slip transition at "
          f"V = {transition_velocity_um_s():.2f} um/s")
    records = write_traces()
    plot(records, HERE / "trace_events.png")
    print(f"wrote {HERE / 'trace_events.png'}")


if __name__ == "__main__":
    main()
