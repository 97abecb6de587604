"""``janssen gap COLUMN.csv SLIDER.csv [STATIC.csv ...]``: the command-line entry."""

import json
import sys

from ..errors import DiagnosticsFailed
from ..fitting import fit_options, input_note
from .data import load_in_order
from .report import format_report, gap_json, write_gap_outputs
from .run import run_gap

__all__ = ["command_gap"]


def command_gap(args) -> int:
    """``janssen gap COLUMN.csv SLIDER.csv [STATIC.csv]``: report, JSON, outputs."""
    fixed, constants, priors = fit_options(args)
    datasets = load_in_order(args.files)
    result = run_gap(datasets, engine=args.engine, draws=args.draws, tune=args.tune,
                     chains=args.chains, seed=args.seed, priors=priors, fixed=fixed,
                     constants=constants, ci_prob=args.ci_prob)
    note = input_note(datasets)  # after the fits, as in janssen fit: a failed run prints its error
    if note:
        print(note, file=sys.stderr)
    if args.out:
        write_gap_outputs(result, args.out)
    if args.json:
        print(json.dumps(gap_json(result)))
    else:
        print(format_report(result))
        if args.out:
            print(f"outputs written to {args.out}")
    bad = {law: f.diagnostics for law, f in result.fits.items() if not f.diagnostics["ok"]}
    if args.strict and bad:
        raise DiagnosticsFailed("; ".join(f"{law}: divergences={d['divergences']}, "
                                          f"max_r_hat={d['max_r_hat']}, "
                                          f"min_ess_bulk={d['min_ess_bulk']}"
                                          for law, d in bad.items()))
    return 0
