"""The ``janssen`` command line (DESIGN.md §6): a thin layer over the library.

Each subcommand parses its options here and calls its body in
:mod:`.commands`, which imports the library it needs only when it runs, so
that ``janssen --help`` and ``janssen check`` start quickly. User mistakes
(:class:`~.errors.InputError`) print one line and exit 2; failed diagnostics
under ``--strict`` exit 3; anything else is a bug and exits 1.
"""

import argparse
import gc
import os
import signal
import sys

# The subcommand bodies are in .commands; each imports the library it needs when it
# runs, so that --help and check stay light (.commands and .output: standard library).
from .commands import COMMANDS
from .engine_names import ENGINES  # the one definition; importing it costs nothing
from .errors import EXIT_BAD_INPUT, EXIT_DIAGNOSTICS, EXIT_FAILURE, DiagnosticsFailed, InputError
from .output import Interrupted, install_signal_handlers, received_signal, report_interrupted

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit status 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _add_fit_options(p):
    p.add_argument("--engine", choices=ENGINES, default="nuts",
                   help="inference engine (default: nuts, NUTS on PyMC's compiled gradient)")
    p.add_argument("--draws", type=int, default=1000, help="posterior draws per chain")
    p.add_argument("--tune", type=int, default=None, help="tuning steps per chain")
    p.add_argument("--chains", type=int, default=2, help="number of chains")
    p.add_argument("--seed", type=int, default=20261214, help="random seed")
    p.add_argument("--ci-prob", type=float, default=0.94, help="credible interval mass")
    p.add_argument("--prior", action="append", default=[], metavar="NAME=DIST(ARGS)",
                   help="override a prior, e.g. --prior 'K=Normal(1.08, 0.1)'")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="fix a parameter (or a constant such as radius_m) to a value; fit "
                        "also takes a record's drive velocity_um_s when it has no such column")
    p.add_argument("--out", metavar="DIR", help="write posterior, summary and figures here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--strict", action="store_true", help="exit 3 if diagnostics fail")


def _add_pool_option(p):
    p.add_argument("--pool", action="append", default=[], metavar="NAME[,NAME...]",
                   help="one value of NAME per file (or per value of a run column), drawn "
                        "from a fitted population NAME_pop_mean, NAME_pop_sd; poolable: "
                        "the levels mu_d_ref, mu_ref_slider, mu_s0, mu_s_static, K, the "
                        "noise terms sigma_*, and slopes named one by one")


class _Version(argparse.Action):
    """``--version``: the installed distribution's, read only when asked (importing
    importlib.metadata costs ~0.1 s that every command would pay at parser build)."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, help="print the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        # local: the package's __version__ reads importlib.metadata, only when asked
        import janssen

        print(f"janssen {janssen.__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``janssen`` with all subcommands."""
    parser = _Parser(prog="janssen", description=(
        "Bayesian inference of wall friction in confined granular columns "
        "(inverted Janssen model of Ovarlez, Kolb & Clément)."))
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("fit", help="fit CSV datasets (the bundled default if none)")
    p.add_argument("files", nargs="*", metavar="FILE")
    _add_fit_options(p)
    p.add_argument("--at", action="append", default=[], metavar="NAME=VALUE[,NAME=VALUE]",
                   help="report p, mu_d (and mu_s(t)) at these conditions; repeatable: "
                        "single NAME=VALUE options combine (--at velocity_um_s=16 --at "
                        "rh_pct=42 is one set; two velocities and one RH are two sets), "
                        "NAME=VALUE,NAME=VALUE is one set as written; names: "
                        "velocity_um_s, rh_pct, stick_time_s; a name not given takes the "
                        "data's median (default: one set at the data's median conditions)")

    _add_pool_option(p)
    p.add_argument("--compare", action="store_true",
                   help="with --pool: PSIS-LOO of complete, partial and no pooling, and "
                        "leave-one-run-out; which predicts a new run best")

    p = sub.add_parser("check", help="validate files, name their scenes, list parameters")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--prior", action="append", default=[], metavar="NAME=DIST(ARGS)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    _add_pool_option(p)
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("gap", help="K or µ: why the column strengthens less than the slider")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="COLUMN.csv [COLUMN2.csv...] SLIDER.csv [SLIDER2.csv...] [STATIC.csv] "
                        "[WALL_STRESS.csv]")
    _add_fit_options(p)
    p.add_argument("--pool", action="append", default=[], metavar="NAME[,NAME...]",
                   help="one value of NAME per file (or per value of a run column) in every "
                        "law, drawn from a fitted population; poolable here: the levels "
                        "mu_d_ref, mu_ref_slider, mu_s_static and the noise terms sigma_* "
                        "(the slopes the gap compares stay shared)")

    p = sub.add_parser("simulate", help="simulate a dataset from a design and parameters")
    p.add_argument("scene", help="column, slider, stickslip, slider_stickslip, static (tripod "
                   "/ static Janssen) or wall_stress")
    p.add_argument("--design", required=True, metavar="DESIGN.csv")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--noise", type=float, default=0.0, metavar="REL",
                   help="relative noise level (0: exact forward values)")
    p.add_argument("--pool", action="append", default=[], metavar="NAME=SD",
                   help="one value of NAME per value of the design's run column, drawn "
                        "about its --set value: V*exp(SD*z) for a positive parameter (SD "
                        "a relative spread, as NAME_pop_sd), V + SD*z for a slope")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv")

    p = sub.add_parser("events", help="slip events from a raw force record")
    p.add_argument("trace", metavar="TRACE.csv")
    p.add_argument("-o", "--output", required=True, metavar="EVENTS.csv")
    p.add_argument("--velocity-um-s", type=float, default=None,
                   help="driving velocity when the record has no velocity_um_s column")
    p.add_argument("--stiffness-N-m", type=float, default=None, dest="stiffness_N_m",
                   help="spring (probe) stiffness k the loading slope is compared with, "
                        "as k*V (default: the paper's probe, 40000 N/m)")
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("sbc", help="simulation-based calibration of a scene")
    p.add_argument("scene", help="column, slider, stickslip, tripod, static_janssen, static "
                                 "(tripod + static Janssen) or a bundled design name")
    p.add_argument("--sims", type=int, default=100)
    p.add_argument("--engine", choices=ENGINES, default="nuts")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per CPU, at most one per "
                        "10 simulations)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("design", help="which measurement to make next, by expected "
                                      "information gain (DESIGN.md §7)")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="the fitted files (for --target gap: COLUMN.csv SLIDER.csv [STATIC...])")
    p.add_argument("--target", required=True, metavar="NAME",
                   help="a parameter or product of the fit (beta_s, b_slider, p, K, ...), "
                        "'gap' (which law holds: shared, K_moves, mu_differs) or "
                        "'one_wall_law' (the gap's static-K check, K(V_slowest) - K_static)")
    p.add_argument("--menu", metavar="MENU.csv", default=None,
                   help="candidate measurements, one per row (default: the apparatus' ranges)")
    p.add_argument("--budget-h", type=float, default=None, metavar="H",
                   help="lab hours of a greedy batch (default: the one best per hour)")
    p.add_argument("--draws", type=int, default=500, help="posterior draws per chain")
    p.add_argument("--chains", type=int, default=2, help="number of chains")
    p.add_argument("--prior", action="append", default=[], metavar="NAME=DIST(ARGS)",
                   help="override a prior of today's fit, as for janssen fit")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="fix a parameter or constant, or give a record's set-up "
                        "(stiffness_N_m, normal_load_N, velocity_um_s), as for janssen fit")
    p.add_argument("--outer", type=int, default=400,
                   help="simulated experiments per candidate (per law for gap)")
    p.add_argument("--seed", type=int, default=20261214, help="random seed")
    p.add_argument("--out", metavar="DIR", help="write design.csv, design.json, design.png")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = sub.add_parser("benchmark", help="error against run time of the engines")
    p.add_argument("--out", metavar="DIR", default="benchmark-output")
    p.add_argument("--quick", action="store_true", help="tiny budgets (for CI)")
    return parser


def main(argv=None) -> int:
    """Run ``janssen``; returns the exit status."""
    args = build_parser().parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")  # figures go to files, never to a window
    # SIGINT and SIGTERM unwind (outputs are then committed whole or not at all).
    install_signal_handlers()
    try:
        status = COMMANDS[args.command](args) or 0
        sys.stdout.flush()  # a closed pipe raises here, not in the interpreter's exit
        # The process ends next: freezing the heap skips a garbage collection of
        # PyMC's object graph at exit (0.7–1.4 s after a fit).
        gc.freeze()
        return status
    except InputError as err:
        print(f"janssen: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except DiagnosticsFailed as err:
        print(f"janssen: diagnostics failed: {err}", file=sys.stderr)
        return EXIT_DIAGNOSTICS
    except BrokenPipeError:
        # the reader of stdout went away (`janssen check F | head`): what it read is
        # whole; stop quietly, as `cat` does, and keep Python from a second error
        # while it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except (KeyboardInterrupt, Interrupted) as err:
        signum = getattr(err, "signum", signal.SIGINT)
        report_interrupted(signum)
        return 128 + signum  # the shell's convention: 130 for Ctrl-C, 143 for SIGTERM
    except Exception as err:  # a bug, not the user's mistake: say so, keep it short
        signum = received_signal()
        if signum is not None:  # the signal's exception, surfacing through compiled code
            report_interrupted(signum)
            return 128 + signum
        if os.environ.get("JANSSEN_DEBUG"):
            raise
        print(f"janssen: internal error: {type(err).__name__}: {err} "
              "(set JANSSEN_DEBUG=1 for the traceback)", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
