"""Run time of slip detection against record length, and of ``janssen events`` whole.

    python -m janssen.inference.validation.bench_events [--out DIR] [--repeats N]
                                                        [--process-repeats N]

Times :func:`janssen.inference.events.find_events` on simulated stick-slip
records at 1 µm/s sampled at 100 Hz (noise 3 mN, jitter, a slip every ~54 s)
of 10⁴ to 10⁶ samples, the median of ``--repeats`` runs each, prints a table
and writes ``DIR/bench_events.png`` (time against samples, log–log) and
``DIR/bench_events.csv``. Then times it on the shipped real stick-slip record
(``data/real``, 2 kHz, spikes, slow slips, quantised) repeated end to end to
10⁶ samples (column ``record`` tells the two apart).

Then the whole command, as a user runs it: ``janssen events FILE -o OUT`` in a
fresh process on two 10⁶-sample CSV files, the simulated record written by
pandas (17-digit numbers, 40 MB) and the real record tiled in its own number
format (27 MB), and the imports alone (``python -c "import
janssen.inference.events"``, with ``pass``, numpy and pandas for scale) and the
floor of a reader built on pandas (its import and ``pandas.read_csv`` of the same
file, no checks, no detection): wall
time and CPU time (user + system, from ``getrusage``), medians of
``--process-repeats`` (3) runs, and the imports' share of the whole. On a
loaded machine the wall time is the CPU time times the contention (the load
average is printed with the table); the CPU time is the figure to compare
between runs. Written to ``DIR/bench_events_process.csv``.
"""

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ...data import DATA_DIR
from ...models import janssen_force
from ...models.trace import simulate_trace
from ..events import find_events
from ..output import atomic_file

__all__ = ["time_detection", "run_process_benchmark", "main"]

SIZES = (10_000, 30_000, 100_000, 300_000, 1_000_000)
RATE_HZ = 100.0
K = 1.08


def _simulated(n, seed):
    """The benchmark's simulated record of ``n`` samples (1 µm/s at 100 Hz)."""
    return simulate_trace(velocity_um_s=1.0, duration_s=(n - 1) / RATE_HZ,
                          sample_rate_hz=RATE_HZ, height_m=0.077, p_s0=K * 0.135,
                          q_s=K * 0.018, force_min_N=0.93 * janssen_force(0.077, p=K * 0.13),
                          force_min_sd_N=0.03, jitter=0.5, seed=seed)


def time_detection(sizes=SIZES, repeats=5, seed=0) -> pd.DataFrame:
    """Median wall time of ``find_events`` for each record length (a DataFrame)."""
    rows = []
    for n in sizes:
        sim = _simulated(n, seed)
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
    t, f = _tiled_real_record(n)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = find_events(t, f, velocity_um_s=1100.0)
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return {"samples": n, "slips": result.summary["n_slips"], "median_s": median,
            "min_s": min(times), "ns_per_sample": 1e9 * median / n,
            "record": "real, tiled"}


def _real_record_path():
    return DATA_DIR / "real" / "spring_slider_k168_v1100.csv"


def _tiled_real_record(n):
    """Times [s] and forces [N] of the real k = 168 N/m record repeated to ``n`` samples."""
    record = pd.read_csv(_real_record_path())
    t0, f0 = record["time_s"].to_numpy(), record["force_N"].to_numpy()
    copies = -(-n // t0.size)
    period = t0[-1] + (t0[1] - t0[0])
    t = (t0[None, :] + period * np.arange(copies)[:, None]).ravel()[:n]
    return t, np.tile(f0, copies)[:n]


def _write_process_inputs(folder, n):
    """The two n-sample CSV files of the whole-process timing: ``{name: (path, options)}``."""
    sim = _simulated(n, seed=0)
    simulated = Path(folder) / "simulated.csv"
    sim.trace.assign(velocity_um_s=1.0).to_csv(simulated, index=False)   # repr: 17 digits
    # The real record's own strings (a 2 kHz instrument's: 4-decimal times, 8-9 digit
    # forces), tiled; times continue at the record's 0.5 ms step.
    lines = _real_record_path().read_text().splitlines()
    forces = [line.split(",")[1] for line in lines[1:]]
    real = Path(folder) / "real_tiled.csv"
    with real.open("w") as out:
        out.write(lines[0] + "\n")
        out.writelines(f"{i * 0.0005:.4f},{forces[i % len(forces)]},1100.0\n" for i in range(n))
    return {"simulated, 1 um/s": (simulated, []),
            "real k=168, tiled": (real, ["--stiffness-N-m", "168"])}


def _child_run(command):
    """Wall and CPU (user + system) time of one child process [s]; it must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run_process_benchmark(n=1_000_000, repeats=3) -> pd.DataFrame:
    """Medians of ``repeats`` runs of ``janssen events`` whole and of its imports.

    Rows ``what`` = the command or the import; columns ``wall_s``, ``cpu_s`` and,
    for the commands, ``import_share_wall`` and ``import_share_cpu`` (the
    import of :mod:`janssen.inference.events`, with Python's start-up, over the
    whole). The runs alternate, so a change of the machine's load hits all alike.
    """
    python = sys.executable
    imports = {"python -c pass": [python, "-c", "pass"],
               "import numpy": [python, "-c", "import numpy"],
               "import pandas": [python, "-c", "import pandas"],
               "import janssen.inference.events": [python, "-c",
                                                   "import janssen.inference.events"]}
    with tempfile.TemporaryDirectory() as folder:
        inputs = _write_process_inputs(folder, n)
        commands = {f"janssen events ({name})": [python, "-m", "janssen.inference.cli", "events",
                                                 str(path), "-o", str(Path(folder) / "e.csv"),
                                                 *options]
                    for name, (path, options) in inputs.items()}
        # The floor of any reader built on pandas: the imports and the fastest
        # parse of the same file (pandas' C parser, no checks), nothing else.
        floors = {f"floor: import pandas + read_csv ({name})":
                  [python, "-c", f"import pandas; pandas.read_csv({str(path)!r}, engine='c')"]
                  for name, (path, _) in inputs.items()}
        every = {**imports, **floors, **commands}
        runs = {what: [] for what in every}
        for _ in range(repeats):
            for what, command in every.items():
                runs[what].append(_child_run(command))
    rows = []
    for what, times in runs.items():
        rows.append({"what": what, "wall_s": statistics.median(w for w, _ in times),
                     "cpu_s": statistics.median(c for _, c in times)})
    table = pd.DataFrame(rows)
    base = table.set_index("what").loc["import janssen.inference.events"]
    is_command = table["what"].str.startswith("janssen events")
    table["import_share_wall"] = np.where(is_command, base["wall_s"] / table["wall_s"], np.nan)
    table["import_share_cpu"] = np.where(is_command, base["cpu_s"] / table["cpu_s"], np.nan)
    return table


def _plot(table, path):
    # matplotlib here: the Agg backend is chosen before pyplot is imported, and only
    # the figure needs it (pyplot: +0.5 s over NumPy)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after use("Agg"), as above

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
    parser.add_argument("--process-repeats", type=int, default=3,
                        help="runs of the whole command and of the imports (median)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = time_detection(repeats=args.repeats)
    print(table.to_string(index=False, formatters={
        "median_s": "{:.4f}".format, "min_s": "{:.4f}".format,
        "ns_per_sample": "{:.0f}".format}))
    with atomic_file(out / "bench_events.csv") as tmp:
        table.to_csv(tmp, index=False)
    _plot(table, out / "bench_events.png")
    print(f"wrote {out / 'bench_events.csv'} and {out / 'bench_events.png'}")
    process = run_process_benchmark(repeats=args.process_repeats)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\nwhole process, 10^6 samples (medians of {args.process_repeats}; "
          f"load average {load} on {os.cpu_count()} cores)")
    print(process.to_string(index=False, na_rep="", formatters={
        "wall_s": "{:.3f}".format, "cpu_s": "{:.3f}".format,
        "import_share_wall": "{:.0%}".format, "import_share_cpu": "{:.0%}".format}))
    with atomic_file(out / "bench_events_process.csv") as tmp:
        process.to_csv(tmp, index=False)
    print(f"wrote {out / 'bench_events_process.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
