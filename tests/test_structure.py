"""The package's structure stays put: no import cycle, no private name used across modules,
tests that mirror the packages, function-local imports that say why.

Every module under ``models/`` and ``inference/`` is parsed with :mod:`ast`
(nothing is imported; the checker is :mod:`helpers.structure`). The tests
fail, naming the modules and lines, on

- an import cycle (a function-local import hides a cycle from Python's
  import machinery, not from this graph);
- a ``_private`` name imported from another module, or read from an imported
  module as ``module._name``;
- a package folder that ``pyproject.toml`` does not list (a non-editable
  install would silently leave it out);
- a test file outside a folder of ``tests/`` that mirrors a package folder
  (``tests/inference/gap/`` for ``inference/gap/``), or a basename used twice;
- an import of a heavy library (:data:`helpers.structure.HEAVY_LIBRARIES`) or
  of a janssen module inside a function, without a comment on the same line or
  directly above its run of imports saying why it is not at the module's top (a
  measured start-up cost, or an optional extra);
- a public module-level name (constant, function, class) that two modules
  define (one name, one meaning; each module's ``main`` excepted).

Each check is also run on small made-up packages, so a test that passes here
could have failed. Cost: well under a second.
"""

import subprocess
import sys
import tomllib

import pytest
from helpers.paths import REPO
from helpers.structure import (
    find_cycles,
    import_graph,
    misplaced_tests,
    module_files,
    package_folders,
    private_imports,
    public_names_defined_twice,
    third_party_internals,
    unexplained_local_imports,
)

#: Top-level folders and the package each one is installed as.
PACKAGES = {"models": "janssen.models", "inference": "janssen.inference"}
#: Folders of the repository a test folder may mirror besides the packages: the notebooks
#: (``tests/notebooks/`` executes them with their runner, ``notebooks/run.py``) and the
#: documentation (``tests/docs/`` checks the built site).
MIRRORED_FOLDERS = {"notebooks", "docs"}
#: Test files directly in ``tests/``: the checks of the layout of the whole package, and
#: the tests of the root package's own module (``api.py``: ``janssen.load``, ``fit``...).
ROOT_TESTS = {"test_structure.py", "test_api.py"}

def _setuptools_config() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def violations(root=REPO) -> dict:
    """Cycles and private imports: ``{(importing module or "cycle", what): message}``."""
    modules = module_files(root, PACKAGES)
    found = {("cycle", members): path for members, path in find_cycles(import_graph(modules))}
    found |= {(m, f"private {what}"): f"{m}, line {line}: imports {what}"
              for m, what, line in private_imports(modules)}
    return found


# ---------------------------------------------------------------------------
# the tests
# ---------------------------------------------------------------------------


def test_no_import_cycle_and_no_private_name_across_modules():
    found = violations()
    assert not found, ("structure violations (fix them):\n  "
                       + "\n  ".join(found[key] for key in sorted(found)))


def test_every_package_folder_is_listed_in_pyproject():
    """A folder with modules that pyproject's package list leaves out would be missing
    from a wheel while the editable install (and so the test suite) still finds it."""
    config = _setuptools_config()
    listed = set(config["packages"])
    on_disk = {name for name, path in module_files(REPO, PACKAGES).items()
               if path.name == "__init__.py"}
    folders_without_init = sorted(
        str(d.relative_to(REPO)) for folder in PACKAGES for d in (REPO / folder).rglob("*")
        if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
        and not (d / "__init__.py").exists())
    assert not folders_without_init, f"module folders without __init__.py: {folders_without_init}"
    missing = sorted(on_disk - listed)
    assert not missing, f"packages on disk that pyproject.toml does not list: {missing}"
    for package in on_disk:
        assert package in listed


def test_tests_mirror_the_packages():
    mirrored = set(package_folders(_setuptools_config())) | MIRRORED_FOLDERS
    found = misplaced_tests(REPO / "tests", mirrored, ROOT_TESTS)
    assert not found, "test layout (tests/ mirrors the packages):\n  " + "\n  ".join(found)


def test_function_local_imports_say_why():
    found = unexplained_local_imports(module_files(REPO, PACKAGES))
    assert not found, (
        "function-local imports of heavy libraries or janssen modules without a comment "
        "saying why (move them to the module's top, or give the measured reason):\n  "
        + "\n  ".join(f"{m}, {line}" for m in sorted(found) for line in found[m]))


def test_no_public_name_means_two_things():
    """A public name (a constant, function or class) is defined in one module only:
    ``SCENES`` once meant three things and ``PRODUCTS`` two opposite mappings."""
    found = public_names_defined_twice(module_files(REPO, PACKAGES))
    assert not found, ("public names defined in more than one module (rename one, or "
                       "import the other):\n  " + "\n  ".join(
                           f"{name}: {', '.join(where)}" for name, where in sorted(found.items())))


def test_checker_finds_a_name_defined_twice(tmp_path):
    modules = _package(tmp_path, {
        "__init__.py": "from .a import TABLE\n",
        "a.py": "TABLE = {'p': 'mu'}\ndef main():\n    pass\n_helper = 1\n",
        "b.py": "TABLE = {'mu': 'p'}\ndef main():\n    pass\n_helper = 2\n",
        "c.py": "from .a import TABLE\nclass Fit:\n    pass\n",
        "d.py": "def Fit():\n    pass\n",
    })
    assert public_names_defined_twice(modules) == {
        "TABLE": ["janssen.models.a", "janssen.models.b"],
        "Fit": ["janssen.models.c", "janssen.models.d"]}


#: The uses of library internals left, each with why; the test fails on any other, and on
#: an entry no longer found (remove it then). Nothing else may join this list.
LIBRARY_INTERNALS_LEFT: dict = {}


def test_no_library_internals_are_read_or_patched():
    """No private name of PyTensor, PyMC, Numba, ArviZ, xarray, SciPy... and no
    assignment to their modules, classes or a model's graph maps: any minor release
    may change a private name, and a patched class changes every caller's compile.
    It found, at d7857ef, ``Mode.function_maker`` and ``pymc.model.core.rewrite_pregrad``
    replaced (compile_cache), ``numba.core.caching._CacheLocator`` subclassed
    (kernel_cache), ``ValueGradFunction._pytensor_function`` read (engines) and
    ``model.rvs_to_values`` written (reuse)."""
    found = {line.split(",")[0] + ": " + line.split(": ", 1)[1]
             for line in third_party_internals(module_files(REPO, PACKAGES))}
    new = sorted(found - set(LIBRARY_INTERNALS_LEFT))
    assert not new, "library internals used (use their public API):\n  " + "\n  ".join(new)
    gone = sorted(set(LIBRARY_INTERNALS_LEFT) - found)
    assert not gone, ("no longer used, remove from LIBRARY_INTERNALS_LEFT:\n  "
                      + "\n  ".join(gone))


def test_version_is_exposed():
    from importlib.metadata import version

    import janssen
    import janssen.inference
    import janssen.models

    assert janssen.__version__ == version("janssen"), janssen.__version__
    assert janssen.models.__version__ == janssen.inference.__version__ == version("janssen")
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "--version"],
                          capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stdout) == (0, f"janssen {version('janssen')}\n"), proc



# ---------------------------------------------------------------------------
# the checker on made-up packages: it does fail
# ---------------------------------------------------------------------------


def _write(root, files):
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def _package(tmp_path, files):
    _write(tmp_path / "models", files)
    return module_files(tmp_path, {"models": "janssen.models"})


def test_checker_finds_a_cycle_hidden_in_a_function(tmp_path):
    modules = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from .b import g\n",
        "b.py": "def g():\n    from . import c\n",
        "c.py": "import janssen.models.a\n",
        "d.py": "from .a import g\n",
    })
    cycles = find_cycles(import_graph(modules))
    assert [members for members, _ in cycles] == [
        "janssen.models.a ↔ janssen.models.b ↔ janssen.models.c"], cycles
    assert "line 2 of b" in cycles[0][1], f"the function-local import is named: {cycles}"


def test_checker_finds_private_imports_and_reads(tmp_path):
    modules = _package(tmp_path, {
        "__init__.py": "from .a import public\n",
        "a.py": "def _hidden(): ...\ndef public(): ...\n",
        "b.py": "from .a import _hidden, public\n",
        "sub/__init__.py": "",
        "sub/c.py": "from .. import a\nx = a._hidden\nfrom ..a import __doc__\n",
    })
    found = sorted((m, what) for m, what, _ in private_imports(modules))
    assert found == [("janssen.models.b", "janssen.models.a._hidden"),
                     ("janssen.models.sub.c", "janssen.models.a._hidden")], found


def test_package_folders_follow_the_package_dir_mapping():
    config = {"packages": ["janssen.models", "janssen.inference", "janssen.inference.gap",
                           "janssen.data"],
              "package-dir": {"janssen.models": "models", "janssen.inference": "inference",
                              "janssen.data": "data"}}
    assert package_folders(config) == {
        "models": "janssen.models", "inference": "janssen.inference",
        "inference/gap": "janssen.inference.gap", "data": "janssen.data"}


def test_checker_finds_misplaced_tests_and_repeated_basenames(tmp_path):
    _write(tmp_path, {name: "" for name in (
        "tests/test_structure.py",           # allowed at the root
        "tests/test_loose.py",               # directly in tests/
        "tests/models/test_friction.py",     # mirrors models/
        "tests/modles/test_typo.py",         # mirrors nothing
        "tests/inference/gap/test_gap.py",   # mirrors inference/gap/
        "tests/inference/test_friction.py",  # basename taken by tests/models/
        "tests/helpers/checks.py",           # not a test file
    )})
    found = misplaced_tests(tmp_path / "tests", {"models", "inference", "inference/gap"},
                            {"test_structure.py"})
    assert [line.split(":")[0].split(" held")[0] for line in found] == [
        "tests/modles/test_typo.py", "tests/test_loose.py", "basename test_friction.py"], found
    assert "tests/inference/test_friction.py, tests/models/test_friction.py" in found[-1], found


@pytest.mark.parametrize("source, unexplained", [
    ("import pymc\n", []),                                            # module top: fine
    ("def f():\n    import pymc\n", ["line 2: pymc"]),
    ("def f():\n    import scipy.stats as st\n", ["line 2: scipy.stats"]),
    ("def f():\n    from arviz_stats import loo\n", ["line 2: arviz_stats"]),
    ("def f():\n    from .b import g\n", ["line 2: .b"]),
    ("def f():\n    from janssen.models import PAPER\n", ["line 2: janssen.models"]),
    ("def f():\n    def g():\n        import pandas\n", ["line 3: pandas"]),  # nested
    ("def f():\n    import json\n    import numpy as np\n", []),    # not heavy, not ours
    ("def f():\n    import pymc  # 1.8 s, not needed by check\n", []),
    ("def f():\n    # pymc: 1.8 s, not needed by check\n    import pymc\n", []),
    ("def f():\n    # why\n\n    import pymc\n", ["line 4: pymc"]),  # comment not adjacent
    ("def f():\n    # why\n    import pymc\n\n    from .b import g\n", []),  # one run
    ("def f():\n    # why\n    import pymc\n    x = 1\n    from .b import g\n",
     ["line 5: .b"]),                                                 # a new run
    ("def f():\n    from . import b\n", ["line 2: .b"]),
    ("def f():\n    x = 1  # a comment on code\n    import pymc\n", ["line 3: pymc"]),
    ("def f():\n    s = '# not a comment'\n    import pymc\n", ["line 3: pymc"]),
    ("def f():\n    from .b import (  # why\n        g,\n    )\n", []),
    ("def f():\n    import nutpie  # noqa: F401\n", ["line 2: nutpie"]),  # no reason
    ("def f():\n    import nutpie  # noqa: F401  (optional extra)\n", []),
])
def test_checker_finds_unexplained_local_imports(tmp_path, source, unexplained):
    modules = _package(tmp_path, {"__init__.py": "", "a.py": source, "b.py": "g = 1\n"})
    found = unexplained_local_imports(modules).get("janssen.models.a", [])
    assert found == unexplained, f"{source!r}: {found}"


def test_checker_finds_library_internals(tmp_path):
    modules = _package(tmp_path, {
        "__init__.py": "",
        "a.py": ("import pymc.model.core as core\n"
                 "from pytensor.compile.mode import Mode\n"
                 "from numba.core.caching import _CacheLocator, FunctionCache\n"
                 "Mode.function_maker = property(lambda self: None)\n"
                 "core.rewrite_pregrad = print\n"
                 "setattr(core, 'x', 1)\n"
                 "def f(fn, model, rv):\n"
                 "    model.rvs_to_values[rv] = 1\n"
                 "    model.rvs_to_transforms.update({})\n"
                 "    return getattr(fn, '_pytensor_function', fn), fn._vm\n"
                 "class C(FunctionCache):\n"
                 "    _impl_class = None\n"
                 "    def _index_key(self):\n"
                 "        pass\n"),
        "b.py": ("import os\n"
                 "from pytensor.graph.op import Op\n"
                 "class Own:\n"
                 "    def __init__(self):\n"
                 "        self._cache = {}\n"
                 "    def get(self):\n"
                 "        return self._cache, self._helper()\n"
                 "    def _helper(self):\n"
                 "        return os._exit\n"
                 "class MyOp(Op):\n"
                 "    def _outputs(self):\n"
                 "        return 1\n"
                 "    def perform(self, node, inputs, out):\n"
                 "        return self._outputs()\n"
                 "def g(fn, model):\n"
                 "    fn.trust_input = True\n"
                 "    model.set_initval(1, 2)\n"
                 "    return model.rvs_to_values[1]\n"),
    })
    found = [line.split(": ", 1)[1] for line in third_party_internals(modules)]
    assert found == [
        "imports numba.core.caching._CacheLocator",
        "assigns Mode.function_maker (of pytensor.compile.mode.Mode)",
        "assigns core.rewrite_pregrad (of pymc.model.core)",
        "setattr on core",
        "writes into model.rvs_to_values",
        "writes into model.rvs_to_transforms",
        "getattr(..., '_pytensor_function')",
        "uses the private attribute ._vm",
        "class C(FunctionCache) overrides the private _impl_class",
        "class C(FunctionCache) overrides the private _index_key",
    ], found
