"""Where a second fit's time goes: compile once, fit many, in one process.

    python -m janssen.inference.validation.bench_refit [FILE ...] [--repeats N]
        [--references pymc,nutpie] [--reference-draws N] [--no-warm] [--warm-tune N]
        [--out FILE]

For each bundled file (default: the default column file and ``stickslip.csv``),
in one process: a first :func:`janssen.inference.fitting.fit` (it compiles),
then ``--repeats`` second fits of the same file read again, as a notebook
would, at the default budget (2 chains × 1000 draws, the ``nuts`` engine).
Printed per file, the minimum over the second fits (the figure a loaded
machine distorts least) and their median, of

- the phases of :attr:`.fitting.FitResult.timing` (:data:`FIT_PHASES`): reading the
  file, building the model, finding and filling the compiled model, the chains'
  starts, the Laplace mode, tuning, draws, log likelihood, posterior
  predictive, summaries and diagnostics, conditions, adequacy checks, and the
  JSON output (:func:`.fitting.result_json`, dumped);
- the compiles of a second fit, counted in one more fit run under cProfile:
  calls of ``pytensor.function`` (PyMC's and ours) and of
  :func:`..compile_cache.compile_function` (ours, cache hits included);
- gradient evaluations of the Laplace mode, the tuning and the draws, and the
  cost of one evaluation of the compiled ``logp, ∇logp`` alone
  (:func:`gradient_cost`: the minimum over many timed loops, at the posterior
  mean), so that tuning and draws split into gradients × cost and the
  sampler's own work per gradient;
- the floor: gradient evaluations per unit of the smallest bulk ESS, times
  :data:`..summary.ESS_BULK_MIN`, times the cost of one gradient.

``--references`` samples the same frozen model (the one the fits ran on) with
PyMC's own NUTS (``pm.sample(nuts_sampler="pymc")``: 1000 tuning steps, or as
many as the draws when fewer; target 0.8, jittered start; one core) and nutpie
(compiled once, sampled twice, the second timed; its defaults, one core), each
at 2 × ``--reference-draws`` (1000) draws, and prints their seconds, gradients
per ESS and seconds per gradient beside ours. PyMC's own NUTS took 558 s on the
column stick-slip file once (its jittered start and diagonal metric on the
K·µs0–K·βs ridge): give it fewer ``--reference-draws`` there.

Then (unless ``--no-warm``) as many warm second fits (:func:`warm_refits`):
``fit(..., warm_start=earlier)`` with the last cold second fit as the earlier one,
each chain keeping its adapted metric and step size and tuning the step size alone
for :data:`..engines.WARM_START_TUNE` steps (``--warm-tune N``: N), from the fit's own
Laplace starts. Their phases are printed beside the cold ones, with the bulk ESS,
R-hat and divergences of both (the same posterior: only the adaptation is
shortened). Nothing is asserted: the figures depend on the machine and its load.
"""

import argparse
import cProfile
import json
import os
import pstats
import statistics
import time
import warnings

import numpy as np
import pymc as pm
import pytensor
from janssen.data import path as data_path

from .. import compile_cache
from ..convergence import ess_bulk
from ..engines import TARGET_ACCEPT, WARM_TUNE, quiet_pymc, run_engine
from ..fitting import DEFAULT_DATASETS, fit, result_json
from ..loading import load_datasets
from ..reuse import compiled_spec
from ..summary import ESS_BULK_MIN
from ..unconstrained import forward_transforms, ravel_point, to_unconstrained, value_layout

__all__ = ["FIT_PHASES", "DEFAULT_FILES", "refit_phases", "warm_refits", "compiles_of_a_fit",
           "gradient_cost", "reference_samplers", "format_refit", "main"]

#: Files measured when none is given.
DEFAULT_FILES = (*DEFAULT_DATASETS, "stickslip.csv")

#: Phases of a fit, in the order they run: (label, key of the timing dict).
FIT_PHASES = (("read file", "read_s"), ("build model", "build_s"),
          ("reuse compiled model", "reuse_s"), ("starts", "compile_s"),
          ("Laplace mode", "laplace_s"), ("tuning", "tune_s"), ("draws", "draws_s"),
          ("tuning + draws, CPU", "sampling_cpu_s"),
          ("posterior tree", "tree_s"),
          ("log likelihood", "log_likelihood_s"), ("posterior predictive", "ppc_s"),
          ("summary, diagnostics", "summary_s"), ("conditions", "conditions_s"),
          ("adequacy", "adequacy_s"), ("JSON output", "output_s"), ("whole fit", "total_s"),
          ("whole fit, CPU", "fit_cpu_s"))


def _one_fit(name, seed, **options):
    """One fit of the bundled ``name`` read afresh (``options``: :func:`.fitting.fit`'s):
    its FitResult and its timing with the file's reading and the JSON output added."""
    start = time.perf_counter()
    datasets = load_datasets([data_path(name)])
    read_s = time.perf_counter() - start
    cpu_start = time.process_time()
    result = fit(datasets, seed=seed, **options)
    cpu_s = time.process_time() - cpu_start
    output_start = time.perf_counter()
    json.dumps(result_json(result))
    t = dict(result.timing)
    t.update(read_s=read_s, fit_cpu_s=cpu_s, output_s=time.perf_counter() - output_start,
             total_s=time.perf_counter() - start,
             ppc_s=t.get("predictive_s", 0.0) - t.get("log_likelihood_s", 0.0))
    return result, t


def refit_phases(name, *, repeats=3, seed=0):
    """``(first fit's timing, [second fits' timings], last FitResult)`` of ``name``."""
    _, first = _one_fit(name, seed)
    seconds, result = [], None
    for _ in range(repeats):
        result, t = _one_fit(name, seed)
        seconds.append(t)
    return first, seconds, result


def warm_refits(name, earlier, *, repeats=3, seed=0, tune=None) -> list:
    """Timings (as :func:`refit_phases`'s) and FitResults of ``repeats`` fits of ``name``
    warm-started from ``earlier`` (``fit(..., warm_start=earlier, tune=tune)``)."""
    return [_one_fit(name, seed, warm_start=earlier, tune=tune)[::-1] for _ in range(repeats)]


def compiles_of_a_fit(name, seed=0) -> dict:
    """Compiles in one more fit of ``name`` (after :func:`refit_phases`), under cProfile:
    ``pytensor_function`` calls and their seconds, ``compile_function`` calls (ours,
    through the on-disk cache: hits included)."""
    before = sum(compile_cache.statistics().values())
    profile = cProfile.Profile()
    profile.enable()
    _one_fit(name, seed)
    profile.disable()
    code = pytensor.function.__code__
    stats = pstats.Stats(profile).stats
    key = (code.co_filename, code.co_firstlineno, code.co_name)
    calls, _, _, cumulative, _ = stats.get(key, (0, 0, 0, 0.0, None))
    return {"pytensor_function": calls, "pytensor_function_s": cumulative,
            "compile_function": sum(compile_cache.statistics().values()) - before}


def gradient_cost(fn, x, *, loops=200, repeats=30) -> float:
    """CPU seconds of one call of ``fn(x)``: the minimum over ``repeats`` timed loops
    of ``loops`` calls (CPU time and the minimum, so that other jobs on the machine
    matter less)."""
    fn(x)
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(loops):
            fn(x)
        best = min(best, (time.process_time() - start) / loops)
    return best


def _posterior_mean_vector(model, tree):
    """The posterior mean of the free variables as the raveled unconstrained vector."""
    post = tree["posterior"]
    forward = forward_transforms(model)
    means = {name: np.asarray(post[name]).mean(axis=(0, 1)) for name in forward}
    return np.ascontiguousarray(ravel_point(to_unconstrained(forward, means),
                                            value_layout(model)))


def _min_ess(tree, names):
    post = tree["posterior"]
    return min(float(ess_bulk(np.asarray(post[n], float))) for n in names if n in post)


def _sampler_row(label, seconds, cpu_s, gradients, min_ess):
    return {"sampler": label, "seconds": seconds, "cpu_s": cpu_s, "gradients": gradients,
            "min_ess": min_ess,
            "gradients_per_ess": gradients / min_ess if min_ess else float("nan"),
            "cpu_s_per_gradient": cpu_s / gradients if gradients else float("nan")}


def _gradients(tree):
    """Gradient evaluations of a tree's draws and, where kept, its tuning."""
    total = float(np.sum(tree["sample_stats"]["n_steps"]))
    if "warmup_sample_stats" in tree.children:
        total += float(np.sum(tree["warmup_sample_stats"]["n_steps"]))
    return total


def reference_samplers(spec, fn, names, *, which=("pymc", "nutpie"), draws=1000,
                       seed=0) -> list:
    """PyMC's own NUTS and nutpie on ``spec.model``, each started where ours starts.

    PyMC: ``pm.sample`` from the spec's chain starts (``initvals``, no jitter of its
    own: ``init="adapt_diag"``), its 1000 tuning steps (as many as the draws when
    fewer), target 0.8, one core. nutpie: its engine (:func:`..engines.run_engine`,
    started about the Laplace mode; nutpie's own start, the support point, leaves
    the column stick-slip chains at F_min = 0 N), our tuning length and target (300,
    0.85), run twice and the second timed (the first compiles). Each row: wall seconds
    of sampling (PyMC's ``sampling_time``), CPU seconds (PyMC's with its compile,
    which every ``pm.sample`` call repeats; nutpie's with our Laplace mode, ~0.05 s),
    gradient evaluations (tuning included), smallest bulk ESS over ``names``."""
    quiet_pymc()
    model, rows = spec.model, []
    initvals = spec.chain_initvals(2, seed)
    if "pymc" in which:
        tune = min(draws, 1000)  # PyMC's default, shortened with the draws
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cpu = time.process_time()
            tree = pm.sample(draws=draws, tune=tune, chains=2, cores=1, random_seed=seed,
                             model=model, initvals=initvals, init="adapt_diag",
                             nuts_sampler="pymc", progressbar=False, discard_tuned_samples=False,
                             compute_convergence_checks=False)
            cpu = time.process_time() - cpu
        rows.append(_sampler_row(f"PyMC pm.sample (tune {tune}, target 0.8; CPU: compile too)",
                                 float(tree["posterior"].attrs.get("sampling_time", np.nan)),
                                 cpu, _gradients(tree), _min_ess(tree, names)))
    if "nutpie" in which:
        try:
            # local: nutpie is an optional extra (pip install janssen[nutpie])
            import nutpie  # noqa: F401  (its absence is the answer)
        except ImportError:
            return rows
        for _ in range(2):  # the first compiles
            start, cpu = time.perf_counter(), time.process_time()
            tree, _ = run_engine(model, engine="nutpie", draws=draws, tune=WARM_TUNE,
                                 chains=2, seed=seed, initvals=initvals, fn=fn,
                                 target_accept=TARGET_ACCEPT)
            seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        rows.append(_sampler_row(f"nutpie, engine nutpie (tune {WARM_TUNE}, target "
                                 f"{TARGET_ACCEPT})", seconds, cpu, _gradients(tree),
                                 _min_ess(tree, names)))
    return rows


def _stat(values):
    values = [v for v in values if v is not None]
    return (min(values), statistics.median(values)) if values else (float("nan"),) * 2


def measure(name, *, repeats=3, references=(), reference_draws=1000, warm=True,
            warm_tune=None, seed=0) -> dict:
    """Everything :func:`format_refit` prints for the bundled file ``name``."""
    first, seconds, result = refit_phases(name, repeats=repeats, seed=seed)
    compiles = compiles_of_a_fit(name, seed)
    warm_fits = warm_refits(name, result, repeats=repeats, seed=seed, tune=warm_tune) \
        if warm else []
    spec, fn = compiled_spec(result.spec)  # the compiled model the fits ran on
    fn.trust_input = True  # as the engine calls it (engines._trusted)
    x = _posterior_mean_vector(spec.model, result.tree)
    cost = gradient_cost(fn, x)
    t = seconds[-1]
    gradients = t["tune_gradients"] + t["draws_gradients"]
    min_ess = result.diagnostics["min_ess_bulk"]
    # the minima over the second fits (the same gradients each: same seed, same draws)
    ours = _sampler_row("ours (engine nuts: Laplace start, tune 300, target 0.85)",
                        min(x["tune_s"] + x["draws_s"] for x in seconds),
                        min(x["sampling_cpu_s"] for x in seconds), gradients, min_ess)
    out = {"file": name, "first": first, "second": seconds, "compiles": compiles,
           "gradient_cost_s": cost, "laplace_evaluations": t["laplace_evaluations"],
           "tune_gradients": t["tune_gradients"], "draws_gradients": t["draws_gradients"],
           "min_ess_bulk": min_ess, "samplers": [ours],
           "floor_s": ours["gradients_per_ess"] * ESS_BULK_MIN * cost,
           "load": os.getloadavg()[0],
           "diagnostics": {"cold": _quality(result), }}
    if warm_fits:
        out["warm"] = [w for w, _ in warm_fits]
        out["diagnostics"]["warm"] = _quality(warm_fits[-1][1])
    if references:
        out["samplers"] += reference_samplers(spec, fn, list(result.summary), which=references,
                                              draws=reference_draws, seed=seed)
    return out


def _quality(result) -> dict:
    """Tuning steps, gradients, smallest bulk ESS, largest R-hat and divergences of a fit."""
    d, t = result.diagnostics, result.timing
    return {"tune": t["tune"], "gradients": t["tune_gradients"] + t["draws_gradients"],
            "min_ess_bulk": d["min_ess_bulk"], "max_r_hat": d["max_r_hat"],
            "divergences": d["divergences"]}


def format_refit(m) -> str:
    """The report of :func:`measure` as text."""
    warm = m.get("warm", [])
    lines = [f"{m['file']}: first fit {m['first']['total_s']:.2f} s; second fits "
             f"(n = {len(m['second'])}), min / median, load {m['load']:.1f}",
             f"  {'':<24}{'cold min':>10}{'median':>10}"
             + (f"{'warm min':>10}{'median':>10}" if warm else "")]
    for label, key in FIT_PHASES:
        lo, med = _stat([t.get(key) for t in m["second"]])
        line = f"  {label:<24}{lo:8.3f} s{med:8.3f} s"
        if warm:
            w_lo, w_med = _stat([t.get(key) for t in warm])
            line += f"{w_lo:8.3f} s{w_med:8.3f} s"
        lines.append(line)
    for label, q in m["diagnostics"].items():
        lines.append(f"  {label}: tune {q['tune']}, {q['gradients']} gradients, min bulk ESS "
                     f"{q['min_ess_bulk']:.0f}, max R-hat {q['max_r_hat']:.4f}, "
                     f"divergences {q['divergences']}")
    c = m["compiles"]
    lines.append(f"  compiles in a second fit: pytensor.function {c['pytensor_function']} "
                 f"({c['pytensor_function_s']:.3f} s under cProfile), compile_function "
                 f"{c['compile_function']}")
    cost = m["gradient_cost_s"]
    lines.append(f"  gradients: Laplace {m['laplace_evaluations']}, tuning "
                 f"{m['tune_gradients']}, draws {m['draws_gradients']}; one logp+dlogp "
                 f"{cost * 1e6:.1f} µs CPU (min of 30 × 200 calls)")
    g = m["tune_gradients"] + m["draws_gradients"]
    lo_c, _ = _stat([t["sampling_cpu_s"] for t in m["second"]])
    lines.append(f"  sampling CPU {lo_c:.3f} s = gradients {g * cost:.3f} s + the sampler's own "
                 f"{lo_c - g * cost:.3f} s ({lo_c / g * 1e6 - cost * 1e6:.1f} µs a gradient)")
    lines.append(f"  floor: {m['samplers'][0]['gradients_per_ess']:.2f} gradients per ESS × "
                 f"{ESS_BULK_MIN} ESS × {cost * 1e6:.1f} µs = {m['floor_s']:.3f} s "
                 f"(min bulk ESS of the default budget {m['min_ess_bulk']:.0f})")
    lines.append(f"  {'sampler':<58}{'wall s':>7}{'CPU s':>7}{'grads':>7}{'min ESS':>8}"
                 f"{'grad/ESS':>9}{'CPU µs/grad':>12}{'CPU s/400 ESS':>14}")
    for row in m["samplers"]:
        per_ess = row["cpu_s_per_gradient"] * row["gradients_per_ess"] * ESS_BULK_MIN
        lines.append(f"  {row['sampler']:<58}{row['seconds']:7.2f}{row['cpu_s']:7.2f}"
                     f"{row['gradients']:7.0f}{row['min_ess']:8.0f}"
                     f"{row['gradients_per_ess']:9.2f}{row['cpu_s_per_gradient'] * 1e6:12.1f}"
                     f"{per_ess:14.3f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """The command line (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", default=list(DEFAULT_FILES),
                        help="bundled files (data/), fitted one at a time")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--references", default="",
                        help="comma-separated: pymc, nutpie")
    parser.add_argument("--reference-draws", type=int, default=1000)
    parser.add_argument("--no-warm", action="store_true",
                        help="no warm second fits (fit(..., warm_start=...))")
    parser.add_argument("--warm-tune", type=int, default=None,
                        help="tuning steps of the warm fits (default WARM_START_TUNE)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="write the measurements as JSON here")
    args = parser.parse_args(argv)
    references = tuple(r for r in args.references.split(",") if r)
    results = []
    for name in args.files:
        m = measure(name, repeats=args.repeats, references=references,
                    reference_draws=args.reference_draws, warm=not args.no_warm,
                    warm_tune=args.warm_tune,
                    seed=args.seed)
        print(format_refit(m), flush=True)
        results.append(m)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
