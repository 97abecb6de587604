"""Run time of slip detection against record length.

    python -m janssen.inference.validation.bench_events [--out DIR] [--repeats N]

Times :func:`janssen.inference.events.find_events` on simulated stick-slip
records at 1 µm/s sampled at 100 Hz (noise 3 mN, jitter, a slip every ~54 s)
of 10⁴ to 10⁶ samples, the median of ``--repeats`` runs each, prints a table
and writes ``DIR/bench_events.png`` (time against samples, log–log) and
``DIR/bench_events.csv``. Then times it on the shipped real stick-slip record
(``data/real``, 2 kHz, spikes, slow slips, quantised) repeated end to end to
10⁶ samples (column ``record`` tells the two apart).
"""

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ...models import janssen_force
from ...models.trace import simulate_trace
from ..events import find_events
from ..output import atomic_file

__all__ = ["run_benchmark", "main"]

SIZES = (10_000, 30_000, 100_000, 300_000, 1_000_000)
RATE_HZ = 100.0
K = 1.08


def run_benchmark(sizes=SIZES, repeats=5, seed=0) -> pd.DataFrame:
    """Median wall time of ``find_events`` for each record length (a DataFrame)."""
    rows = []
    for n in sizes:
        sim = simulate_trace(velocity_um_s=1.0, duration_s=(n - 1) / RATE_HZ,
                             sample_rate_hz=RATE_HZ, height_m=0.077, p_s0=K * 0.135,
                             q_s=K * 0.018, force_min_N=0.93 * janssen_force(0.077, p=K * 0.13),
                             force_min_sd_N=0.03, jitter=0.5, seed=seed)
        t = sim.trace["time_s"].to_numpy()
        f = sim.trace["force_N"].to_numpy()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            result = find_events(t, f, velocity_um_s=1.0)
            times.append(time.perf_counter() - start)
        median = statistics.median(times)
        rows.append({"samples": t.size, "slips": result.summary["n_slips"], "median_s": median,
                     "min_s": min(times), "ns_per_sample": 1e9 * median / t.size})
        rows[-1]["record"] = "simulated"
    rows.append(_real_row(max(sizes), repeats))
    return pd.DataFrame(rows)


def _real_row(n, repeats):
    """Timing on the real k = 168 N/m record tiled to ``n`` samples."""
    real = Path(__file__).resolve().parents[1] / "data" / "real" / "spring_slider_k168_v1100.csv"
    record = pd.read_csv(real)
    t0, f0 = record["time_s"].to_numpy(), record["force_N"].to_numpy()
    copies = -(-n // t0.size)
    period = t0[-1] + (t0[1] - t0[0])
    t = (t0[None, :] + period * np.arange(copies)[:, None]).ravel()[:n]
    f = np.tile(f0, copies)[:n]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = find_events(t, f, velocity_um_s=1100.0)
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return {"samples": n, "slips": result.summary["n_slips"], "median_s": median,
            "min_s": min(times), "ns_per_sample": 1e9 * median / n,
            "record": "real, tiled"}


def _plot(table, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6), constrained_layout=True)
    sim = table[table["record"] == "simulated"]
    real = table[table["record"] != "simulated"]
    ax.loglog(sim["samples"], sim["median_s"], "o-", label="find_events (median)")
    ax.loglog(real["samples"], real["median_s"], "s", label="real record, tiled")
    n = np.array([sim["samples"].min(), sim["samples"].max()])
    ax.loglog(n, sim["median_s"].iloc[-1] * n / n[-1], "--", color="0.6", label="∝ samples")
    ax.set_xlabel("record length [samples]")
    ax.set_ylabel("wall time [s]")
    ax.set_title("slip detection, 1 µm/s at 100 Hz", fontsize=9)
    ax.legend(fontsize=8)
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m janssen.inference.validation.bench_events",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench-events-output", metavar="DIR")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = run_benchmark(repeats=args.repeats)
    print(table.to_string(index=False, formatters={
        "median_s": "{:.4f}".format, "min_s": "{:.4f}".format,
        "ns_per_sample": "{:.0f}".format}))
    with atomic_file(out / "bench_events.csv") as tmp:
        table.to_csv(tmp, index=False)
    _plot(table, out / "bench_events.png")
    print(f"wrote {out / 'bench_events.csv'} and {out / 'bench_events.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
