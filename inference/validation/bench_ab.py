"""The speed rows of ``janssen benchmark``, two source trees against each other, interleaved.

    python -m janssen.inference.validation.bench_ab BEFORE AFTER [--rounds N] [--out FILE]
                             [--rows fit,fit_stickslip,gap,sbc] [--cache-root DIR]

``BEFORE`` and ``AFTER`` are two checkouts of janssen, each with its own
``.venv`` (``make .venv/.stamp-dev``): ``git worktree add --detach DIR COMMIT``.
Each round runs every row once in each tree, pair by pair, the tree that goes
first alternating between rounds, so that a change of the machine's load falls
on both alike. The rows are those of :func:`.benchmark.speed_table` and
:func:`.benchmark.gap_speed`: ``janssen fit --json`` (the default file),
``janssen fit data/stickslip.csv --json``, ``janssen gap`` of the four bundled
files (``--json``), ``janssen sbc column --sims 60 --json`` and, with
``sbc_stickslip`` among the rows, ``janssen sbc stickslip --sims 100 --workers 2
--json``. A first round fills both trees' on-disk caches (compiled functions,
Numba's kernels) and is not counted; give ``--cache-root`` on a machine with more
worktrees than the user cache keeps environments (:func:`run_ab`).

Printed per row: the minimum and median wall and CPU seconds (user + system of
the process and its children) of each tree, the median of the paired differences
AFTER − BEFORE with their range, and the 1-minute load average over the run.
On a machine shared with other jobs the minimum and the CPU time are the figures
least distorted by the load; nothing is asserted.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import time
from pathlib import Path

__all__ = ["AB_ROWS", "run_ab", "format_ab", "main"]

#: Row name → arguments of ``janssen`` (files relative to the tree's ``data/``).
AB_ROWS = {
    "fit": ["fit", "--json"],
    "fit_stickslip": ["fit", "data/stickslip.csv", "--json"],
    "gap": ["gap", "data/column_velocity_rh.csv", "data/slider_rh40.csv", "data/tripod.csv",
            "data/static_janssen.csv", "--json"],
    "sbc": ["sbc", "column", "--sims", "60", "--json"],
    "sbc_stickslip": ["sbc", "stickslip", "--sims", "100", "--workers", "2", "--json"],
}


def _run(tree: Path, args, cache=None) -> dict:
    """One run of ``janssen ARGS`` in ``tree``'s venv: wall, CPU, load before, exit code.
    ``cache``: the tree's own ``JANSSEN_CACHE_DIR``."""
    cmd = [str(tree / ".venv" / "bin" / "python"), "-m", "janssen.inference.cli", *args]
    env = {**os.environ, **({"JANSSEN_CACHE_DIR": str(cache)} if cache else {})}
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load": load, "returncode": proc.returncode,
            "error": proc.stderr.strip().splitlines()[-1:] if proc.returncode else []}


def run_ab(before, after, *, rounds=3, rows=tuple(AB_ROWS), cache_root=None,
           echo=print) -> dict:
    """``{row: {"before": [runs], "after": [runs]}}`` over ``rounds`` counted rounds.

    ``cache_root``: each tree gets its own on-disk caches under it
    (``JANSSEN_CACHE_DIR=cache_root/before``, ``.../after``). The user cache keeps the
    compiled graphs of :data:`..compile_cache.KEEP_ENVIRONMENTS` source trees only: on
    a machine where more worktrees fit, one tree's entries are pruned by another's
    runs, and its fits compile again (a stick-slip fit +4–5 s CPU)."""
    trees = {"before": Path(before), "after": Path(after)}
    caches = ({side: Path(cache_root) / side for side in trees} if cache_root
              else dict.fromkeys(trees))
    out = {row: {"before": [], "after": []} for row in rows}
    for r in range(rounds + 1):  # round 0 warms the caches
        for row in rows:
            order = ("before", "after") if r % 2 else ("after", "before")
            for side in order:
                run = _run(trees[side], AB_ROWS[row], caches[side])
                if r:
                    out[row][side].append(run)
                if echo:
                    echo(f"round {r}{' (warm-up)' if not r else ''} {row:<14} {side:<7} "
                         f"{run['wall_s']:7.1f} s wall {run['cpu_s']:7.1f} s CPU  load "
                         f"{run['load']:.1f}" + (f"  exit {run['returncode']}: {run['error']}"
                                                 if run["returncode"] else ""))
    return out


def _stats(runs, key):
    values = [r[key] for r in runs if r["returncode"] == 0]
    return (min(values), statistics.median(values)) if values else (float("nan"),) * 2


def format_ab(result) -> str:
    """The table: per row and tree min/median wall and CPU, paired differences, load."""
    lines = [f"{'row':<14}{'tree':<8}{'min wall':>10}{'med wall':>10}{'min CPU':>10}"
             f"{'med CPU':>10}"]
    for row, sides in result.items():
        for side in ("before", "after"):
            (wmin, wmed), (cmin, cmed) = _stats(sides[side], "wall_s"), _stats(sides[side],
                                                                                "cpu_s")
            lines.append(f"{row:<14}{side:<8}{wmin:>9.2f}s{wmed:>9.2f}s{cmin:>9.2f}s"
                         f"{cmed:>9.2f}s")
        pairs = [(a["wall_s"] - b["wall_s"], a["cpu_s"] - b["cpu_s"])
                 for a, b in zip(sides["after"], sides["before"], strict=True)
                 if a["returncode"] == 0 and b["returncode"] == 0]
        loads = [r["load"] for s in sides.values() for r in s]
        if pairs:
            dw, dc = [p[0] for p in pairs], [p[1] for p in pairs]
            lines.append(f"{'':<14}after − before, median of {len(pairs)} pairs: wall "
                         f"{statistics.median(dw):+.2f} s ({min(dw):+.2f} … {max(dw):+.2f}), "
                         f"CPU {statistics.median(dc):+.2f} s ({min(dc):+.2f} … {max(dc):+.2f})"
                         f"; load {min(loads):.1f}–{max(loads):.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """The command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--rows", default="fit,fit_stickslip,gap,sbc")
    parser.add_argument("--out", help="write the runs as JSON here")
    parser.add_argument("--cache-root", help="each tree's own on-disk caches under this "
                        "folder (JANSSEN_CACHE_DIR), warmed by the first round")
    args = parser.parse_args(argv)
    rows = [r for r in args.rows.split(",") if r]
    unknown = [r for r in rows if r not in AB_ROWS]
    if unknown:
        parser.error(f"unknown rows {unknown}; known: {', '.join(AB_ROWS)}")
    result = run_ab(args.before, args.after, rounds=args.rounds, rows=rows,
                    cache_root=args.cache_root)
    print(format_ab(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
