"""The bodies of the ``janssen`` subcommands: parsed options in, plain calls out.

:mod:`.cli` parses the command line and calls one ``command_*`` here with the
argparse Namespace; each turns the options into the plain arguments of the
library (:mod:`.fitting`, :mod:`.gap`, :mod:`.events`, :mod:`.simulation`,
:mod:`.validation`), prints, and returns the exit status. No library function
takes a Namespace. The fitting commands (``fit``, ``gap``, ``sbc``) end alike
(:func:`_finish`): the output folder written whole, then one JSON object or
the text report, then, under ``--strict``, a failure that exits 3.

Imports of the library are inside each command (each marked by a comment):
imported up front, the libraries of all seven commands cost every start,
``janssen --help`` included, about 4 s more (``python -c "import numpy; import
janssen.inference.commands, janssen.inference.fitting, janssen.inference.gap,
janssen.inference.validation.calibration, janssen.inference.validation.benchmark,
janssen.inference.events, janssen.inference.simulation"`` against ``python -c
"import numpy"``, medians of 3 on two loaded cores); ``janssen events`` and
``janssen check`` load no PyMC (``import pymc``: +1 s over NumPy).
"""

import json
import sys
import time
from pathlib import Path

from .errors import DiagnosticsFailed, InputError
from .output import check_output_location

__all__ = ["COMMANDS", "command_fit", "command_check", "command_gap", "command_simulate",
           "command_events", "command_sbc", "command_benchmark", "command_design"]


def _out_folder(out) -> None:
    """Refuse an ``--out`` that is a file or cannot be written, before any work (exit 2)."""
    if out and Path(out).exists() and not Path(out).is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    check_output_location(out)  # unwritable or full: exit 2 before sampling


def _fit_options(args, setup=()):
    """The options ``fit`` and ``gap`` share, checked and parsed:
    ``(fixed, constants, priors)``; ``setup``: the record set-up names ``--set`` may
    give too (``fit``: :data:`.settings.RECORD_SETUP`)."""
    # when the command runs: each loads only its own library (see the module docstring)
    from janssen.models.constants import PAPER

    from .fitting import check_budget, parse_priors, parse_settings

    check_budget(draws=args.draws, tune=args.tune, chains=args.chains, ci_prob=args.ci_prob)
    _out_folder(args.out)
    fixed, constants = parse_settings(args.set, PAPER, setup=setup)
    return fixed, constants, parse_priors(args.prior)


def _cache_compiles() -> None:
    """Rewritten graphs from the on-disk cache (:mod:`.compile_cache`) for this command:
    the commands that compile models (fit, gap, sbc, benchmark) turn it on."""
    # when the command runs: PyTensor is imported only by the commands that compile
    from .compile_cache import enable

    enable()


def _note(datasets) -> None:
    """The ignored-columns / how-read note line on stderr (after the work: a run
    that fails prints its error line only)."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .fitting import input_note

    note = input_note(datasets)
    if note:
        print(note, file=sys.stderr)


def _finish(args, *, write, payload, text) -> None:
    """The end of a fitting command: ``--out`` written whole, then JSON or text."""
    if args.out:
        write(args.out)
    if args.json:
        print(json.dumps(payload()))
        return
    print(text())
    if args.out:
        print(f"outputs written to {args.out}")


def _strict(args, failed: dict) -> None:
    """Under ``--strict``, failed sampler diagnostics (``{what: diagnostics}``) exit 3."""
    if args.strict and failed:
        raise DiagnosticsFailed("; ".join(
            f"{what + ': ' if what else ''}divergences={d['divergences']}, "
            f"max_r_hat={d['max_r_hat']}, min_ess_bulk={d['min_ess_bulk']}"
            for what, d in failed.items()))


# ---------------------------------------------------------------------- fit, check

def command_fit(args) -> int:
    """``janssen fit FILE... [--at ...] [--out DIR] [--json] [--strict]``."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .conditions import format_conditions, parse_at, table_notes
    from .fitting import (
        beta_s_notes,
        check_conditions,
        declared_setup,
        fit,
        load_inputs,
        result_json,
        write_outputs,
    )
    from .pooling.compare import format_compare
    from .pooling.report import format_runs
    from .settings import RECORD_SETUP
    from .summary import diagnostics_advice, format_footer, format_table

    _cache_compiles()

    fixed, constants, priors = _fit_options(args, setup=RECORD_SETUP)
    requested = parse_at(args.at)
    datasets = load_inputs(args.files, setup=declared_setup(args.set))
    check_conditions(datasets, requested, fixed, constants)  # before sampling: exit 2
    pool = _pool_names(args, datasets, fixed)  # refusals before sampling: exit 2

    def fit_run(files, *, pool=pool, mode="partial"):
        return fit(files, engine=args.engine, draws=args.draws, tune=args.tune,
                   chains=args.chains, seed=args.seed, priors=priors, fixed=fixed,
                   constants=constants, ci_prob=args.ci_prob,
                   predictive=bool(args.out) or args.compare, at=requested, pool=pool,
                   pool_mode="none" if mode == "none" else "partial")

    result = fit_run(datasets)
    compared = None
    if args.compare:
        # only --compare runs it (arviz's LOO: +2.9 s)
        from .pooling.compare import compare_pooling

        compared = compare_pooling(datasets, pool, result, fit_run, constants)
    _note(datasets)
    for line in result.conditions.get("notes", []):
        print(f"janssen: note: {line}", file=sys.stderr)

    def text():
        labels, notes = table_notes(result.conditions.get("parameter_conditions", {}),
                                    result.summary)
        lines = [f"janssen fit: {', '.join(result.spec.scenes)} scene(s) from "
                 f"{len(result.inputs)} file(s), engine {result.engine}, "
                 f"{result.timing['wall_s']:.1f} s",
                 format_table(result.summary, result.ci_prob, labels=labels, notes=notes)]
        lines += [format_runs(result.spec, result.summary, result.runs, result.ci_prob)] \
            if result.runs else []
        extra = format_conditions(result.conditions, result.ci_prob)
        lines += [extra] if extra else []
        lines += [f"assumed for {path}: {'; '.join(what)}"
                  for path, what in result.assumed.items()]
        lines += [format_compare(compared)] if compared else []
        lines.append(format_footer(result.diagnostics, result.adequacy))
        lines += [f"note: {line}" for line in diagnostics_advice(
            result.summary, result.diagnostics, draws=args.draws)]
        lines += [f"note: {line}" for line in beta_s_notes(result)]
        return "\n".join(lines)

    _finish(args, write=lambda out: write_outputs(result, out),
            payload=lambda: {**result_json(result),
                             **({"compare": compared} if compared else {})}, text=text)
    _strict(args, {} if result.diagnostics["ok"] else {"": result.diagnostics})
    if args.strict and not result.adequacy["ok"]:
        # A model that does not describe the data is as unusable as a failed sampler.
        raise DiagnosticsFailed(result.adequacy["verdict"])
    return 0


def _pool_names(args, datasets, fixed) -> tuple:
    """``--pool`` names, checked against the data before any sampling (exit 2)."""
    # when the command runs (NumPy and the model's run plan only)
    from janssen.models.pooling import parse_pool

    from .pooling.report import pool_plan

    names = parse_pool(getattr(args, "pool", ()))
    if getattr(args, "compare", False) and not names:
        raise InputError("--compare compares pooling: give --pool NAME")
    pool_plan(datasets, names, fixed)
    return names


def command_check(args) -> int:
    """``janssen check FILE... [--json]``: validate, name the scenes, list parameters."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .fitting import (
        check_pop_sd_priors,
        check_report,
        declared_setup,
        load_inputs,
        parse_priors,
    )
    from .pooling.report import format_pool_check, pool_check

    datasets = load_inputs(args.files, setup=declared_setup(args.set))
    report = check_report(datasets, settings=args.set, prior_texts=args.prior)
    names, priors = _pool_names(args, datasets, ()), parse_priors(args.prior)
    check_pop_sd_priors(priors, names)
    pooled = pool_check(datasets, names, (), priors=priors)
    report.update({"pool": pooled} if pooled else {})
    _note(datasets)
    if args.json:
        print(json.dumps(report))
        return 0
    for f in report["files"]:
        print(f"{f['path']}: scene {f['scene']} ({f['kind']}), {f['rows']} rows")
    for path, what in report.get("assumed", {}).items():
        print(f"assumed for {path}: {'; '.join(what)}")
    if "k_prior" in report:
        print(report["k_prior"])
    print("parameters the model holds:")
    # as wide as the longest name (sigma_slider_stickslip is 22), so the priors line up
    width = max([15, *(len(r["name"]) for r in report["parameters"])])
    for r in report["parameters"]:
        if "fixed_product" in r:
            print(f"  {r['name']:<{width}} {r['fixed_product']} = K·{r['name']} fixed at "
                  f"{r['fixed']:g} ({r['name']} = {r['fixed_product']}/K follows K)")
        elif "fixed" in r:
            print(f"  {r['name']:<{width}} fixed at {r['fixed']:g}")
        else:
            extra = f"  [sampled as {r['sampled_as']}]" if "sampled_as" in r else ""
            print(f"  {r['name']:<{width}} {r['prior']:<45} {r['why']}{extra}")
    if pooled:
        print(format_pool_check(pooled))
    sys.stdout.flush()
    return 0


# ----------------------------------------------------------------------------- gap

def command_gap(args) -> int:
    """``janssen gap COLUMN.csv SLIDER.csv [STATIC.csv ...] [--pool NAME] [--out DIR]
    [--json]``."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .gap import format_report, gap_json, load_in_order, run_gap, write_gap_outputs

    _cache_compiles()

    # NumPy only: the --pool names (run_gap refuses what no law pools before compiling)
    from janssen.models.pooling import parse_pool

    fixed, constants, priors = _fit_options(args)
    datasets = load_in_order(args.files)
    result = run_gap(datasets, engine=args.engine, draws=args.draws, tune=args.tune,
                     chains=args.chains, seed=args.seed, priors=priors, fixed=fixed,
                     constants=constants, ci_prob=args.ci_prob, pool=parse_pool(args.pool))
    _note(datasets)
    _finish(args, write=lambda out: write_gap_outputs(result, out),
            payload=lambda: gap_json(result), text=lambda: format_report(result))
    _strict(args, {law: f.diagnostics for law, f in result.fits.items()
                   if not f.diagnostics["ok"]})
    return 0


# ------------------------------------------------------------------ simulate, events

def command_simulate(args) -> int:
    """``janssen simulate SCENE --design DESIGN.csv --set NAME=VALUE... -o OUT.csv``:
    one summary line on stderr, nothing on stdout."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .simulation import write_simulation

    print(write_simulation(args.scene, args.design, args.output, settings=args.set,
                           noise=args.noise, seed=args.seed, pool=args.pool), file=sys.stderr)
    return 0


def command_events(args) -> int:
    """``janssen events TRACE.csv -o EVENTS.csv [--velocity-um-s V] [--stiffness-N-m K]
    [--json]``."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .events import write_events

    _, payload, text = write_events(args.trace, args.output, velocity_um_s=args.velocity_um_s,
                                    stiffness_N_m=args.stiffness_N_m)
    print(json.dumps(payload) if args.json else text)
    return 0


# --------------------------------------------------------------- sbc, benchmark

def command_sbc(args) -> int:
    """``janssen sbc SCENE [--sims N] [--engine E] [--workers N | --scheduler ADDRESS]``."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .validation.calibration import format_sbc_table, run_sbc, sbc_json, write_sbc_outputs

    _cache_compiles()

    _out_folder(args.out)  # before minutes of simulations, not after
    step = max(1, args.sims // 10)
    t0 = time.perf_counter()

    def progress(done, total):
        if done % step == 0 or done == total:
            print(f"janssen sbc: {done}/{total} simulations ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)

    result = run_sbc(args.scene, sims=args.sims, engine=args.engine, seed=args.seed,
                     workers=args.workers, scheduler=args.scheduler, progress=progress)
    _finish(args, write=lambda out: write_sbc_outputs(result, out),
            payload=lambda: sbc_json(result), text=lambda: format_sbc_table(result))
    if not result["completed"]:
        raise RuntimeError(f"no simulation completed: {next(iter(result['failed'].values()))}")
    return 0


def command_benchmark(args) -> int:
    """``janssen benchmark [--out DIR] [--quick]``."""
    # when the command runs: each loads only its own library (see the module docstring)
    from .validation.benchmark import write_benchmark

    _cache_compiles()

    print(write_benchmark(args.out, quick=args.quick,
                          log=lambda line: print(line, file=sys.stderr)))
    print(f"outputs written to {args.out}")
    return 0


# -------------------------------------------------------------------------- design

def command_design(args) -> int:
    """``janssen design FILE... --target NAME [--menu MENU.csv] [--budget-h H] [--json]
    [--out DIR]``."""
    # when the command runs: each loads only its own library (see the module docstring)
    from janssen.models.constants import PAPER

    from .design.menu import read_menu
    from .fitting import check_budget, declared_setup, load_inputs, parse_priors, parse_settings
    from .settings import RECORD_SETUP

    check_budget(draws=args.draws, tune=None, chains=args.chains, ci_prob=0.94)
    if args.outer < 2:
        raise InputError("--outer must be at least 2")
    _out_folder(args.out)
    # as for fit: a record's set-up (a slider on a spring) and today's priors and fixed values
    fixed, constants = parse_settings(args.set, PAPER, setup=RECORD_SETUP)
    priors = parse_priors(args.prior)
    menu = read_menu(args.menu) if args.menu else None  # a bad menu: exit 2 before fitting
    # the design package (Numba's solvers) and the gap's (PyMC) once the menu is read
    from .design.report import design_json, format_design_report, write_design_outputs
    from .design.run import GAP_TARGET, run_design
    from .gap import load_in_order

    _cache_compiles()
    datasets = load_in_order(args.files) if args.target == GAP_TARGET \
        else load_inputs(args.files, setup=declared_setup(args.set))
    result = run_design(datasets, target=args.target, menu=menu, budget_h=args.budget_h,
                        draws=args.draws, chains=args.chains, seed=args.seed,
                        outer=args.outer, priors=priors, fixed=fixed, constants=constants)
    _note(datasets)
    _finish(args, write=lambda out: write_design_outputs(result, out),
            payload=lambda: design_json(result), text=lambda: format_design_report(result))
    return 0


#: ``janssen SUBCOMMAND`` → its body (:mod:`.cli` dispatches on it).
COMMANDS = {"fit": command_fit, "check": command_check, "gap": command_gap,
            "simulate": command_simulate, "events": command_events, "sbc": command_sbc,
            "benchmark": command_benchmark, "design": command_design}
