"""Execute the analysis notebooks with nbclient into an output folder.

    python notebooks/run.py                          # all notebooks, 1000 draws
    python notebooks/run.py --draws 150 --jobs 2 --out /tmp/nb
    python notebooks/run.py 03_stickslip_aging.ipynb
    python notebooks/run.py --strip                  # clear outputs of the stored notebooks

Each notebook runs in a fresh kernel of *this* interpreter: a kernel spec
pointing at ``sys.executable`` is written to a temporary folder and used
explicitly, so the venv's ipykernel and janssen are used whatever other Jupyter
kernels are installed. The kernel gets ``JANSSEN_NOTEBOOK_DRAWS`` (the one
setting that scales every fit in the notebooks) and the output folder as
working directory. The executed notebooks (with outputs) and every figure as a
PNG (``<notebook>-<cell>-<n>.png``) are written to ``--out``; the stored
notebooks in ``notebooks/`` are not touched and stay without outputs. A cell
error stops that notebook, is printed, and makes the exit status 1.

``tests/notebooks/test_notebooks.py`` uses :func:`execute_all` from here, and
keeps what it executed for the documentation (:func:`write_executed` into
:data:`EXECUTED_DIR`): ``make docs`` renders those copies when their
:func:`fingerprint` (the notebook and the code and data it runs) is current, and
executes the notebooks itself, as the test does, when it is not. So the site
shows what the tests ran.
"""

import argparse
import asyncio
import base64
import hashlib
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

__all__ = ["NOTEBOOK_DIR", "DRAWS_VARIABLE", "EXECUTED_DIR", "DOCS_DRAWS", "Run", "notebooks",
           "execute_all", "save_figures", "strip_outputs", "fingerprint", "write_executed",
           "current_executed", "main"]

NOTEBOOK_DIR = Path(__file__).resolve().parent
REPO = NOTEBOOK_DIR.parent
#: Where executed copies are kept for the documentation (``docs/``, not in git).
EXECUTED_DIR = REPO / "docs" / "_generated" / "notebooks"
#: Draws per chain of the executed copies the documentation renders: the test suite's
#: (``tests/notebooks/test_notebooks.py``), so that one run serves both.
DOCS_DRAWS = 150
#: What a notebook's outputs depend on besides itself: the package's code and data.
_INPUTS = ("__init__.py", "api.py", "models", "inference", "data", "notebooks/figures")
#: The one setting that scales every fit in the notebooks (posterior draws per chain).
DRAWS_VARIABLE = "JANSSEN_NOTEBOOK_DRAWS"
KERNEL_NAME = "janssen-notebooks"


class Run(NamedTuple):
    """Outcome of one notebook: the executed ``NotebookNode``, the error or None, seconds."""

    path: Path
    nb: object
    error: Exception | None
    seconds: float


def notebooks() -> list[Path]:
    """The analysis notebooks, in reading order."""
    return sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))


def _kernel_manager(spec_root: Path):
    """An async kernel manager whose only kernel spec is ``sys.executable -m ipykernel``."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager

    specs = KernelSpecManager(kernel_dirs=[str(spec_root)], ensure_native_kernel=False)
    return AsyncKernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=specs)


async def _execute_all(paths, *, draws, cwd, timeout, jobs):
    import nbformat
    from ipykernel.kernelspec import write_kernel_spec
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    env = {**os.environ, DRAWS_VARIABLE: str(draws)}
    slots = asyncio.Semaphore(jobs)
    with tempfile.TemporaryDirectory(prefix="janssen-kernel-") as spec_root:
        write_kernel_spec(path=Path(spec_root) / KERNEL_NAME)

        async def one(path):
            async with slots:
                nb = nbformat.read(path, as_version=4)
                client = NotebookClient(nb, km=_kernel_manager(Path(spec_root)),
                                        timeout=timeout,
                                        resources={"metadata": {"path": str(cwd)}})
                start = time.perf_counter()
                try:
                    await client.async_execute(env=env)
                    error = None
                except CellExecutionError as err:
                    error = err
                return Run(Path(path), nb, error, time.perf_counter() - start)

        return await asyncio.gather(*(one(p) for p in paths))


def execute_all(paths, *, draws: int, cwd, timeout: int = 1800, jobs: int = 1) -> list[Run]:
    """Run each notebook top to bottom in its own kernel; returns one :class:`Run` each.

    Parameters
    ----------
    paths : list of path
        The ``.ipynb`` files to run (not modified).
    draws : int
        Value of ``JANSSEN_NOTEBOOK_DRAWS`` in the kernels.
    cwd : path
        Working directory of the kernels.
    timeout : int
        Seconds allowed per cell.
    jobs : int
        Notebooks run at the same time (each kernel mostly uses one core).

    Returns
    -------
    list of Run
        In the order of ``paths``; ``error`` holds the
        ``nbclient.exceptions.CellExecutionError`` of the first failing cell
        (its message shows the cell and the traceback).
    """
    return asyncio.run(_execute_all(list(paths), draws=draws, cwd=cwd, timeout=timeout,
                                    jobs=jobs))


def save_figures(nb, out_dir, stem) -> list[Path]:
    """Write every PNG output of an executed notebook to ``out_dir``; returns the paths."""
    written = []
    for i, cell in enumerate(nb.cells):
        pngs = [o["data"]["image/png"] for o in cell.get("outputs", [])
                if "data" in o and "image/png" in o["data"]]
        for k, data in enumerate(pngs):
            path = Path(out_dir) / f"{stem}-{i:02d}-{k}.png"
            path.write_bytes(base64.b64decode(data))
            written.append(path)
    return written


def strip_outputs(path) -> bool:
    """Clear the outputs and execution counts of a stored notebook in place.

    Returns whether the file changed. Cell ids and metadata are kept, so that a
    diff shows only what was edited.
    """
    import nbformat

    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    text = nbformat.writes(nb) + "\n"
    if Path(path).read_text(encoding="utf-8") == text:
        return False
    Path(path).write_text(text, encoding="utf-8")
    return True


def fingerprint(path, *, draws: int) -> str:
    """SHA-256 of a notebook, the draws it runs with, and every file of the package's
    code and data it reads (:data:`_INPUTS`): an executed copy with this fingerprint
    shows what executing the notebook now would show (up to the machine)."""
    digest = hashlib.sha256(f"draws {draws}\n".encode())
    files = [Path(path)]
    for name in _INPUTS:
        root = REPO / name
        files += sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in
                        p.parts) if root.is_dir() else [root]
    for file in files:
        digest.update(f"{file.relative_to(REPO) if file.is_relative_to(REPO) else file}\n"
                      .encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()


def write_executed(run: Run, out_dir=EXECUTED_DIR, *, fingerprint: str) -> Path | None:
    """Keep a successful run's executed notebook in ``out_dir``, stamped with the
    ``fingerprint`` of what it ran (taken before it ran); a failed run is not kept.
    Written whole (a temporary file renamed), so a reader never sees half of it."""
    import nbformat

    if run.error is not None:
        return None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run.nb.metadata["janssen"] = {"fingerprint": fingerprint}
    target = out / run.path.name
    tmp = target.with_suffix(f".{os.getpid()}.part")
    nbformat.write(run.nb, tmp)
    os.replace(tmp, target)
    return target


def current_executed(path, out_dir=EXECUTED_DIR, *, draws: int = DOCS_DRAWS) -> bool:
    """Whether ``out_dir`` holds an executed copy of notebook ``path`` that is current."""
    import nbformat

    copy = Path(out_dir) / Path(path).name
    if not copy.is_file():
        return False
    stamp = nbformat.read(copy, as_version=4).metadata.get("janssen", {})
    return stamp.get("fingerprint") == fingerprint(path, draws=draws)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="*", help="notebook names (default: all)")
    parser.add_argument("--draws", type=int, default=1000,
                        help=f"{DRAWS_VARIABLE}: posterior draws per chain (default 1000)")
    parser.add_argument("--out", default="notebook-output",
                        help="folder for the executed notebooks and their figures")
    parser.add_argument("--jobs", type=int, default=1, help="notebooks run at once")
    parser.add_argument("--timeout", type=int, default=3600, help="seconds per cell")
    parser.add_argument("--strip", action="store_true",
                        help="only clear the outputs of the stored notebooks, run nothing")
    args = parser.parse_args(argv)
    if args.draws < 1 or args.jobs < 1:
        parser.error("--draws and --jobs must be at least 1")

    import nbformat

    chosen = [NOTEBOOK_DIR / Path(n).name for n in args.notebooks] or notebooks()
    missing = [p.name for p in chosen if not p.exists()]
    if missing:
        parser.error(f"no such notebook in {NOTEBOOK_DIR}: {', '.join(missing)}")
    if args.strip:
        for path in chosen:
            print(f"{path.name}: {'stripped' if strip_outputs(path) else 'already clean'}")
        return 0
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    runs = execute_all(chosen, draws=args.draws, cwd=out, timeout=args.timeout,
                       jobs=args.jobs)
    for run in runs:
        nbformat.write(run.nb, out / run.path.name)  # partial outputs too, when it failed
        if run.error is not None:
            print(f"{run.path.name}: FAILED after {run.seconds:.0f} s\n{run.error}",
                  file=sys.stderr)
            continue
        figures = save_figures(run.nb, out, run.path.stem)
        print(f"{run.path.name}: {run.seconds:.0f} s, {len(figures)} figures "
              f"-> {out / run.path.name}")
    return 1 if any(run.error is not None for run in runs) else 0


if __name__ == "__main__":
    sys.exit(main())
