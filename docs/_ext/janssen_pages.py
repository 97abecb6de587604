"""Pages generated from the code at every build, so that they cannot drift from it.

Connected to Sphinx's ``builder-inited`` event, before any page is read:

- ``_generated/formats.md``: the kinds of file and their columns, the rule of
  every cell, the units converted, and what an absent optional column makes a
  fit assume, from the reader's tables (:data:`janssen.inference.reading.KINDS`,
  ``CELL_RULES``, ``UNIT_FACTORS``, ``ALIASES``) and
  :data:`janssen.inference.loading.ASSUMED`;
- ``_generated/parameters.md``: every parameter's default prior and why
  (:data:`janssen.models.priors.DEFAULT_PRIORS`, ``RATIONALE``), and what the
  model of each bundled file holds (``janssen.check`` of that file);
- ``_generated/cli.md``: ``janssen --help`` and every subcommand's ``--help``,
  from the parser the command line runs (:func:`janssen.inference.cli.build_parser`);
- ``_generated/confusion.md``: the gap verdict's confusion matrix, from the
  study's stored runs (``notebooks/figures/gap_confusion.csv``) through
  :func:`janssen.inference.gap.study.table`;
- ``_generated/notebooks/*.ipynb``: the executed notebooks. The test suite keeps
  its runs there (``tests/notebooks/test_notebooks.py``); a notebook without a
  current copy (its fingerprint: the notebook, the draws, the package's code and
  data) is executed here, as the test executes it (``notebooks/run.py``).

A generated file is rewritten only when its text changes, so that Sphinx's
incremental build rebuilds only what changed.
"""

import contextlib
import importlib.util
import io
import os
import re
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
REPO = DOCS.parent
GENERATED = DOCS / "_generated"


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def _cell(text) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _code(names) -> str:
    return ", ".join(f"`{n}`" for n in names) if names else "—"


# ------------------------------------------------------------------- formats

def formats_page() -> str:
    from janssen.inference.loading import ASSUMED
    from janssen.inference.reading import (
        ALIASES,
        CELL_RULES,
        KINDS,
        LABEL_COLUMNS,
        PER_FILE_COLUMNS,
        UNIT_FACTORS,
    )

    markers = ", ".join(f"`{spec.detect}` for a {spec.label}" for spec in KINDS.values()
                        if spec.detect)
    out = ["## The kinds of file\n\n",
           "A file's kind is decided by its header. A marker column decides it alone "
           f"({markers}); otherwise the kind is the one whose required columns the header "
           "holds, and a header that fits several, or none, is refused with what each "
           "kind needs. Every kind also accepts the label column(s) "
           f"{_code(LABEL_COLUMNS)}.\n\n"]
    rows = []
    for spec in KINDS.values():
        required = " or ".join("(" + _code(alt) + ")" for alt in spec.required)
        defaults = ", ".join(f"`{c}` = {v}" for c, v in spec.defaults)
        rows.append([f"**{spec.label}**", spec.scene, required, _code(spec.optional),
                     defaults or "—", f"`{spec.detect}`" if spec.detect else "—"])
    out.append(_table(["kind", "scene", "required columns", "optional columns",
                       "default when absent", "marker column"], rows))
    missing = [(spec.label, spec.missing_ok) for spec in KINDS.values() if spec.missing_ok]
    out.append("\nEmpty cells are errors, except in "
               + "; ".join(f"a {label}'s {_code(cols)} (missing samples)"
                           for label, cols in missing)
               + ", and the forces of rows recorded as steady in a stick-slip file. "
               f"Columns that describe a whole file's set-up, {_code(PER_FILE_COLUMNS)}, "
               "hold one value per file.\n")

    out.append("\n## The rule of every cell\n\n")
    out.append("Each rule is checked on every finite value of its column; the first cell "
               "that breaks one stops the read with this message, naming the file, the "
               "row (the file's own line number) and the column (exit status 2, nothing "
               "written). The plausible ranges catch a unit mistake, not physics.\n\n")
    rows = []
    for column, rules in CELL_RULES.items():
        for _, message in rules:
            rows.append([f"`{column}`", message.replace("{v:g}", "*x*")])
    out.append(_table(["column", "refused when"], rows))

    out.append("\n## Other units\n\n")
    out.append("A column may be given in another unit, named in its header (`force_mN`, "
               "`height_cm`) or in brackets as spreadsheets write it (`Force [mN]`, "
               "`Height (mm)`); it is converted, with a note. Unit symbols are "
               "case-sensitive (mN is not MN); `u` stands for µ.\n\n")
    rows = [[f"`{own}`", ", ".join(f"`{unit}` (×{factor:g})" for unit, factor in other.items())]
            for own, other in UNIT_FACTORS.items()]
    out.append(_table(["the column's unit", "accepted instead (factor to the column's unit)"],
                      rows))
    rows = [[f"`{alias}`", f"`{name}`", meaning] for alias, (name, meaning) in ALIASES.items()]
    out.append("\nOther spellings:\n\n" + _table(["header", "read as", "asserts"], rows))

    out.append("\n## What an absent optional column means\n\n")
    out.append("A file without an optional column still fits; the report says what was "
               "assumed (`\"assumed\"` in the JSON):\n\n")
    rows = [[kind, f"`{column}`", text] for (kind, column), text in ASSUMED.items()]
    out.append(_table(["kind", "absent column", "the fit assumes"], rows))
    return "".join(out)


# ---------------------------------------------------------------- parameters

def parameters_page() -> str:
    import janssen
    from janssen.data import DATA_DIR
    from janssen.models.priors import DEFAULT_PRIORS, RATIONALE

    out = ["## Parameters and their default priors\n\n"]
    rows = [[f"`{name}`", f"`{prior}`", RATIONALE.get(name, "")]
            for name, prior in DEFAULT_PRIORS.items()]
    out.append(_table(["parameter", "default prior", "why"], rows))
    out.append("\n## What the model of each bundled file holds\n\n"
               "`janssen check FILE` of each file in `data/` (all simulated at the "
               "paper's values, see `data/README.md`): the model holds only the "
               "parameters its data inform.\n\n")
    rows = []
    for path in sorted(DATA_DIR.glob("*.csv")):
        report = janssen.check(path)
        names = [r["name"] for r in report["parameters"]]
        rows.append([f"`{path.name}`", ", ".join(report["scene"]), _code(names)])
    out.append(_table(["file", "scene", "parameters"], rows))
    return "".join(out)


# --------------------------------------------------------------- command line

#: Width of the generated help text (argparse wraps to the terminal's, $COLUMNS): fixed,
#: so that the page does not depend on the terminal that built it.
HELP_COLUMNS = "88"


def _help(parser, args) -> str:
    buffer = io.StringIO()
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = HELP_COLUMNS
    try:
        with contextlib.redirect_stdout(buffer), contextlib.suppress(SystemExit):
            parser.parse_args([*args, "--help"])
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved
    return buffer.getvalue()


def cli_page() -> str:
    from janssen.inference import errors
    from janssen.inference.cli import build_parser
    from janssen.inference.commands import COMMANDS

    top = _help(build_parser(), [])
    # the subcommands' one-line help, as `janssen --help` lists them
    summary = dict(re.findall(r"^ {4}(\w+)\s{2,}(.+)$", top, flags=re.M))
    out = ["## Subcommands\n\n",
           _table(["command", "what it does"],
                  [[f"[`janssen {name}`](#janssen-{name})", summary.get(name, "")]
                   for name in COMMANDS]),
           "\n```text\n$ janssen --help\n" + top + "```\n"]
    for name in COMMANDS:
        out.append(f"\n(janssen-{name})=\n## `janssen {name}`\n\n{summary.get(name, '')}.\n\n"
                   f"```text\n$ janssen {name} --help\n{_help(build_parser(), [name])}```\n")
    out.append("\n## Exit status\n\n" + _table(["status", "meaning"], [
        [str(errors.EXIT_OK), "done"],
        [str(errors.EXIT_FAILURE), "anything else (a bug: one line, `JANSSEN_DEBUG=1` for "
                                   "the traceback)"],
        [str(errors.EXIT_BAD_INPUT), "bad input or usage: one line on stderr naming the "
                                     "file, row and column; nothing written"],
        [str(errors.EXIT_DIAGNOSTICS), "sampler diagnostics failed, or the model misfits "
                                       "the data, under `--strict`"],
        ["130, 143", "interrupted (Ctrl-C, SIGTERM): the previous output or none is left"]]))
    return "".join(out)


# ------------------------------------------------------------------------ gap

def confusion_page() -> str:
    import pandas as pd
    from janssen.inference.gap.study import table

    counts = table(pd.read_csv(REPO / "notebooks" / "figures" / "gap_confusion.csv")
                   .to_dict("records"))
    header = ["truth \\ verdict", *map(str, counts.columns)]
    rows = [[f"**{case}**", *(str(v) for v in row)] for case, row in counts.iterrows()]
    return _table(header, rows)


# ------------------------------------------------------------------ notebooks

def _runner():
    spec = importlib.util.spec_from_file_location("notebook_runner",
                                                  REPO / "notebooks" / "run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def executed_notebooks(log) -> list:
    """The executed copies, executing the notebooks that have no current one."""
    runner = _runner()
    stale = [p for p in runner.notebooks() if not runner.current_executed(p)]
    if stale:
        log(f"janssen_pages: executing {len(stale)} notebook(s) without a current "
            f"executed copy ({', '.join(p.name for p in stale)}), "
            f"{runner.DOCS_DRAWS} draws")
        stamps = {p.name: runner.fingerprint(p, draws=runner.DOCS_DRAWS) for p in stale}
        with tempfile.TemporaryDirectory(prefix="janssen-docs-nb-") as work:
            runs = runner.execute_all(stale, draws=runner.DOCS_DRAWS, cwd=work, timeout=900,
                                      jobs=2)
        failed = [run for run in runs if run.error is not None]
        for run in runs:
            runner.write_executed(run, fingerprint=stamps[run.path.name])
        if failed:
            raise RuntimeError("notebook(s) failed: " + "; ".join(
                f"{run.path.name}: {str(run.error).splitlines()[-1]}" for run in failed))
    keep = {p.name for p in runner.notebooks()}
    for old in runner.EXECUTED_DIR.glob("*.ipynb"):
        if old.name not in keep:
            old.unlink()
    return sorted(runner.EXECUTED_DIR.glob("*.ipynb"))


# ------------------------------------------------------- what the site must hold

def required_names() -> dict:
    """``{page: [text that must appear on it]}``: every subcommand and every option of
    the command line on ``cli.html``, every public API name on ``api.html``."""
    import janssen
    from janssen.inference.cli import build_parser
    from janssen.inference.commands import COMMANDS

    cli = []
    for name in COMMANDS:
        cli.append(f"janssen {name}")
        cli += sorted(set(re.findall(r"(?<![\w-])--?[a-zA-Z][\w-]*",
                                     _help(build_parser(), [name]))))
    api = [f"janssen.{name}" for name in janssen.__all__ if not name.startswith("_")]
    return {"cli.html": cli, "api.html": api}


def site_omissions(html_dir, required=None) -> list:
    """The ``(page, text)`` pairs of :func:`required_names` missing from a built site."""
    import html

    missing = []
    for page, names in (required or required_names()).items():
        path = Path(html_dir) / page
        text = html.unescape(re.sub(r"<[^>]+>", "", path.read_text(encoding="utf-8"))) \
            if path.is_file() else ""
        missing += [(page, name) for name in names if name not in text]
    return missing


def check_site(app, exception) -> None:
    """After a successful HTML build: fail it if a subcommand, an option or an API name
    is missing from the site."""
    if exception is None and app.builder.format == "html":
        missing = site_omissions(app.outdir)
        if missing:
            from sphinx.errors import ExtensionError

            raise ExtensionError("missing from the site: " + ", ".join(
                f"{text!r} on {page}" for page, text in missing))


def generate(app) -> None:
    from sphinx.util import logging

    log = logging.getLogger(__name__).info
    # furo's code styles (a11y_pygments) call logging.basicConfig(level=INFO) when
    # imported, which would fill the build's output with every library's INFO records
    # (arviz, pytensor); the root logger back at Python's default level
    import logging as stdlib_logging

    stdlib_logging.getLogger().setLevel(stdlib_logging.WARNING)
    _write(GENERATED / "formats.md", formats_page())
    _write(GENERATED / "parameters.md", parameters_page())
    _write(GENERATED / "cli.md", cli_page())
    _write(GENERATED / "confusion.md", confusion_page())
    executed_notebooks(log)


def setup(app):
    app.connect("builder-inited", generate)
    app.connect("build-finished", check_site)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
