"""The package's structure stays put: no import cycle, no private name used across modules.

Every module under ``models/`` and ``inference/`` is parsed with :mod:`ast`
(nothing is imported); each ``import`` and ``from … import`` statement,
module-level or inside a function, is an edge of the import graph of
``janssen.models`` and ``janssen.inference``. The tests fail, naming the
modules, on

- an import cycle (a function-local import hides a cycle from Python's
  import machinery, not from this graph);
- a ``_private`` name imported from another module, or read from an imported
  module as ``module._name``;
- a package folder that ``pyproject.toml`` does not list (a non-editable
  install would silently leave it out).

The checker itself is tested on small made-up packages, so a test that
passes here could have failed. Cost: well under a second.
"""

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Top-level folders and the package each one is installed as.
PACKAGES = {"models": "janssen.models", "inference": "janssen.inference"}

# ---------------------------------------------------------------------------
# the checker
# ---------------------------------------------------------------------------


def module_files(root: Path, packages: dict) -> dict:
    """``{dotted module name: path}`` of every ``.py`` file under the package folders."""
    out = {}
    for folder, package in packages.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = path.relative_to(root / folder).with_suffix("").parts
            if "__pycache__" in parts:
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((package, *parts))] = path
    return out


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    """Absolute name of ``from <level dots><target> import …`` written in ``module``."""
    if level == 0:
        return target or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imports_of(module: str, path: Path, modules: dict):
    """``[(imported module, private name or None, line)]`` of every import in ``path``.

    ``from pkg import name`` where ``pkg.name`` is a module is an import of
    that module; ``module._name`` reads of an imported module count as
    private-name imports.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    found, aliases = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in modules:
                    found.append((a.name, None, node.lineno))
                    aliases[a.asname or a.name] = a.name
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(module, is_package, node.level, node.module)
            for a in node.names:
                sub = f"{source}.{a.name}"
                if sub in modules:
                    found.append((sub, None, node.lineno))
                    aliases[a.asname or a.name] = sub
                elif source in modules:
                    private = a.name.startswith("_") and not a.name.startswith("__")
                    found.append((source, a.name if private else None, node.lineno))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            found.append((aliases[node.value.id], node.attr, node.lineno))
    return found


def import_graph(modules: dict) -> dict:
    """``{module: {imported module: first line}}`` within the packages (self-imports dropped)."""
    graph = {}
    for name, path in modules.items():
        edges = {}
        for target, _, line in imports_of(name, path, modules):
            if target != name:
                edges.setdefault(target, line)
        graph[name] = edges
    return graph


def find_cycles(graph: dict) -> list:
    """Every strongly connected component with more than one module.

    Tarjan's algorithm. Returns ``[(modules joined by ↔, one cycle through
    them as a → b (line) → … → a)]``.
    """
    index, low, stack, on_stack, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(set(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [(" ↔ ".join(sorted(comp)), _cycle_in(graph, comp)) for comp in comps]


def _cycle_in(graph, comp) -> str:
    """A readable cycle ``a (line) → b (line) → … → a`` inside one component."""
    start = min(comp)
    path, seen, v = [start], {start}, start
    while True:
        nxt = sorted(w for w in graph[v] if w in comp)
        w = next((w for w in nxt if w == start), None) or next(
            (w for w in nxt if w not in seen), nxt[0])
        path.append(f"{w} (line {graph[v][w]} of {v.rsplit('.', 1)[-1]})")
        if w == start or w in seen:
            return " → ".join(path)
        seen.add(w)
        v = w


def private_imports(modules: dict) -> list:
    """``[(importing module, "module._name", line)]`` across modules."""
    out = []
    for name, path in modules.items():
        for target, private, line in imports_of(name, path, modules):
            if private and target != name:
                out.append((name, f"{target}.{private}", line))
    return out


def violations(root: Path = ROOT) -> dict:
    """All violations: ``{(importing module or "cycle", what): message with lines}``."""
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
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    on_disk = {name for name, path in module_files(ROOT, PACKAGES).items()
               if path.name == "__init__.py"}
    folders_without_init = sorted(
        str(d.relative_to(ROOT)) for folder in PACKAGES for d in (ROOT / folder).rglob("*")
        if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
        and not (d / "__init__.py").exists())
    assert not folders_without_init, f"module folders without __init__.py: {folders_without_init}"
    missing = sorted(on_disk - listed)
    assert not missing, f"packages on disk that pyproject.toml does not list: {missing}"
    for package in on_disk:
        assert package in listed


def test_version_is_exposed():
    from importlib.metadata import version

    import janssen.inference
    import janssen.models

    assert janssen.models.__version__ == janssen.inference.__version__ == version("janssen")


# ---------------------------------------------------------------------------
# the checker on a made-up package: it does fail
# ---------------------------------------------------------------------------


def _package(tmp_path, files):
    for rel, text in files.items():
        path = tmp_path / "models" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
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
