"""How long the whole ``janssen gap`` takes, and where the time goes (measured, never asserted).

:func:`time_gap` runs the command on the four bundled files (column against
velocity and RH, slider, tripod, static Janssen; sensitivity included: three
fits, and ten settings by reweighting or refits) in a fresh process
``repeats`` times and prints, for each run and as medians, the wall time,
the CPU time of the process (user + system, ``RUSAGE_CHILDREN``), the
machine's load average, and the phases ``run_gap`` records in ``timing``,
wall and CPU (compilation of the three laws, the three fits, their LOO and
findings, the sensitivity settings); what is left of the wall time is the
process start-up, imports and the report. docs/speed.md's gap timing and
``janssen benchmark``'s gap section come from it
(``python -m janssen.inference.gap.timing [REPEATS]``).

Measured (``python -m janssen.inference.gap.timing 3`` on the two idle cores,
load 0.4–0.9): median 18.0 s wall, 18.2 s CPU (runs 24.6, 17.9, 18.0 s: the
first compiled afresh, the others took the rewritten graphs from
:mod:`janssen.inference.compile_cache`); CPU by phase of a run from the cache:
compile 4.8 (11.1 afresh), three fits 8.1, their LOO 0.5, ten sensitivity
settings (all reweighted) 1.7, start-up, imports and report ≈ 2.7. The 20 s
target is met from the second run on a machine (docs/speed.md).

The figure depends on the machine's load (on a shared two-core machine the
wall time is the CPU time times up to the load average divided by 2), so
CPU time is the comparable number between runs, and ratios are measured
within one run.
"""

import json
import os
import resource
import statistics
import subprocess
import sys
import time

from janssen.data import path

__all__ = ["GAP_FILES", "PHASES", "CPU_PHASES", "time_gap", "main"]


#: The bundled files of the ``janssen gap`` command in docs/gap.md.
GAP_FILES = ("column_velocity_rh.csv", "slider_rh40.csv", "tripod.csv", "static_janssen.csv")

#: Phases of ``run_gap``'s ``timing`` (seconds), in the order they run.
PHASES = ("compile_s", "base_fits_s", "base_s", "sensitivity_s", "wall_s")

#: The CPU seconds ``run_gap`` records for its phases (comparable under load).
CPU_PHASES = ("compile_cpu_s", "base_fits_cpu_s", "base_loo_cpu_s", "sensitivity_cpu_s")


def _one_run(files, extra_args):
    cmd = [sys.executable, "-m", "janssen.inference.cli", "gap", *files, "--json", *extra_args]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    run = {"wall_s": wall, "cpu_s": cpu, "load_before": load, "load_after": os.getloadavg()[0],
           "returncode": proc.returncode}
    if proc.returncode == 0:
        timing = json.loads(proc.stdout).get("timing", {})
        run["run_gap"] = {k: timing[k] for k in (*PHASES, *CPU_PHASES, "refits", "reweighted")
                          if k in timing}
        run["startup_s"] = wall - timing.get("wall_s", float("nan"))
    else:
        run["error"] = proc.stderr.strip().splitlines()[-1:] or [""]
    return run


def time_gap(repeats=3, *, files=None, extra_args=(), echo=print) -> dict:
    """Time the whole ``janssen gap`` of the bundled files ``repeats`` times.

    Parameters
    ----------
    repeats : int
        Fresh processes, one after the other (3 gives a median of 3).
    files : sequence of path, optional
        Default: :data:`GAP_FILES` from the bundled data.
    extra_args : sequence of str
        More options for the command (``--draws 300``...).
    echo : callable
        Where the figures are printed (``print``; ``None`` for silence).

    Returns
    -------
    dict
        ``gap_s`` and ``gap_cpu_s`` (medians, seconds), ``runs`` (each run's
        wall, CPU, load average before and after, ``run_gap`` phases and
        ``startup_s``), ``target_s`` = 20.
    """
    files = [str(f) for f in (files or [path(name) for name in GAP_FILES])]
    runs = []
    for i in range(repeats):
        run = _one_run(files, list(extra_args))
        runs.append(run)
        if echo:
            echo(_run_line(i + 1, run))
    ok = [r for r in runs if r["returncode"] == 0]
    out = {"gap_s": statistics.median(r["wall_s"] for r in ok) if ok else float("nan"),
           "gap_cpu_s": statistics.median(r["cpu_s"] for r in ok) if ok else float("nan"),
           "runs": runs, "target_s": 20.0}
    if echo:
        echo(f"janssen gap (4 bundled files, sensitivity included), median of {len(ok)}: "
             f"{out['gap_s']:.1f} s wall, {out['gap_cpu_s']:.1f} s CPU (target 20 s)")
    return out


def _run_line(i, run) -> str:
    if run["returncode"] != 0:
        return f"run {i}: exit {run['returncode']}: {run['error'][0]}"
    p = run["run_gap"]
    cpu = {k: p.get(f"{k}_cpu_s", float("nan"))
           for k in ("compile", "base_fits", "base_loo", "sensitivity")}
    parts = [f"compile {p['compile_s']:.1f} ({cpu['compile']:.1f})",
             f"3 fits {p['base_fits_s']:.1f} ({cpu['base_fits']:.1f})",
             f"their LOO {p['base_s'] - p['compile_s'] - p['base_fits_s']:.1f} "
             f"({cpu['base_loo']:.1f})",
             f"sensitivity, {p.get('reweighted', '?')} reweighted + {p.get('refits', '?')} "
             f"refits {p['sensitivity_s']:.1f} ({cpu['sensitivity']:.1f})",
             f"start-up, imports, report {run['startup_s']:.1f}"]
    return (f"run {i}: {run['wall_s']:.1f} s wall, {run['cpu_s']:.1f} s CPU, load "
            f"{run['load_before']:.1f}→{run['load_after']:.1f}; phases wall (CPU) "
            + ", ".join(parts) + " s")


def main(argv=None) -> int:
    """``python -m janssen.inference.gap.timing [REPEATS] [-- OPTIONS...]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    time_gap(int(argv[0]) if argv else 3, extra_args=extra)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
