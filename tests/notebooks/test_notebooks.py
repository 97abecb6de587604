"""The analysis notebooks run end to end, and are stored without outputs.

Every ``notebooks/NN_*.ipynb`` is executed top to bottom with nbclient by
:func:`notebooks/run.py::execute_all`, in a fresh kernel of this interpreter
(an explicit kernel spec pointing at ``sys.executable``, so the venv's
ipykernel and janssen are used, not whatever ``python3`` kernel is installed),
with ``JANSSEN_NOTEBOOK_DRAWS`` small and a temporary working directory. Any
cell error fails the test of that notebook, with the cell and traceback in the
message. The figures and numbers are not checked here (each notebook checks
its own invariants, e.g. the transition velocity against the stick-time
solver); the tests prove that the notebooks run on the current API.

Cost: all notebooks run in one module fixture, two at a time (each kernel
mostly uses one core): 1.5 to 3.5 minutes on a shared two-core machine,
dominated by 04_gap (3 NUTS fits and 8 refits with LOO, about 100 s however
few the draws: compilation and LOO dominate).
Needs the dev extras nbclient, nbformat and ipykernel.
"""

import ast
import importlib.util
import json
import sys
from pathlib import Path

import pytest
from helpers.paths import REPO

NOTEBOOK_DIR = REPO / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))
#: Posterior draws per chain in the test runs (the notebooks default to 1000).
TEST_DRAWS = 150
#: The slowest notebooks, started first.
LONGEST = ["04_gap.ipynb", "05_engines.ipynb"]


def _runner():
    spec = importlib.util.spec_from_file_location("notebook_runner", NOTEBOOK_DIR / "run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cells(path):
    return json.loads(path.read_text(encoding="utf-8"))["cells"]


def _source(cell):
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """``{name: Run}`` of every notebook, executed two at a time.

    The successful runs are kept for the documentation (``docs/_generated/notebooks/``,
    stamped with the fingerprint of the code and data they ran): ``make docs`` renders
    them instead of executing the notebooks again, so the site shows what was tested.
    """
    runner = _runner()
    assert TEST_DRAWS == runner.DOCS_DRAWS, "the documentation renders the tests' runs"
    # Longest first, so that the two slots finish together (04_gap alone is about
    # as long as the other four).
    order = sorted(NOTEBOOKS, key=lambda p: (p.name not in LONGEST, LONGEST.index(p.name)
                                             if p.name in LONGEST else 0, p.name))
    stamps = {p.name: runner.fingerprint(p, draws=TEST_DRAWS) for p in order}
    runs = runner.execute_all(order, draws=TEST_DRAWS, cwd=tmp_path_factory.mktemp("nb"),
                              timeout=900, jobs=2)
    for run in runs:
        runner.write_executed(run, fingerprint=stamps[run.path.name])
    return {run.path.name: run for run in runs}


def test_the_seven_notebooks_are_there():
    names = [p.name for p in NOTEBOOKS]
    assert names == ["01_janssen_screening.ipynb", "02_velocity_humidity.ipynb",
                     "03_stickslip_aging.ipynb", "04_gap.ipynb", "05_engines.ipynb",
                     "06_slider_stickslip.ipynb", "07_design.ipynb"], names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_without_error(path, executed):
    run = executed[path.name]
    assert run.error is None, f"{path.name} failed after {run.seconds:.0f} s:\n{run.error}"


def test_kernel_is_this_interpreter(tmp_path):
    """The runner's kernel is ``sys.executable`` (this venv), whatever kernels are installed."""
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(
        "import os, sys\nprint(sys.executable)\nprint(os.environ['JANSSEN_NOTEBOOK_DRAWS'])")]
    path = tmp_path / "probe.ipynb"
    nbformat.write(nb, path)
    (run,) = _runner().execute_all([path], draws=7, cwd=tmp_path)
    assert run.error is None, run.error
    executable, draws = run.nb.cells[0].outputs[0]["text"].split()
    assert Path(executable) == Path(sys.executable), (executable, sys.executable)
    assert draws == "7"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_stored_notebook_has_no_outputs(path):
    cells = _cells(path)
    dirty = [i for i, c in enumerate(cells) if c["cell_type"] == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: cells {dirty} carry outputs; store it stripped"


def _private_names(code):
    """Names starting with ``_`` imported from janssen or reached as attributes."""
    tree = ast.parse("\n".join(line for line in code.splitlines()
                               if not line.lstrip().startswith("%")))  # IPython magics
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("janssen"):
            found += [a.name for a in node.names if a.name.startswith("_")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                and not node.attr.startswith("__"):
            found.append(node.attr)
    return found


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_shape(path):
    """Question first, the one draws setting in the first code cell, public API only,
    'What we learned' last."""
    cells = _cells(path)
    assert cells[0]["cell_type"] == "markdown" and "**Question.**" in _source(cells[0])
    first_code = next(c for c in cells if c["cell_type"] == "code")
    assert 'os.environ.get("JANSSEN_NOTEBOOK_DRAWS", "1000")' in _source(first_code)
    assert cells[-1]["cell_type"] == "markdown"
    assert "## What we learned" in _source(cells[-1])
    code = "\n".join(_source(c) for c in cells if c["cell_type"] == "code")
    assert not _private_names(code), f"{path.name} uses private names {_private_names(code)}"
