"""The structure checker: import graph, private names, test layout, function-local imports.

Every rule reads source with :mod:`ast` and :mod:`tokenize`; nothing is
imported. ``tests/test_structure.py`` applies the rules to the repository and
to small made-up packages (so that each check is seen to fail).

- :func:`import_graph`, :func:`find_cycles`, :func:`private_imports`: each
  ``import`` and ``from … import`` statement, module-level or inside a
  function, is an edge of the graph of ``janssen.models`` and
  ``janssen.inference``;
- :func:`misplaced_tests`: a test file's folder mirrors a package folder
  (``tests/inference/gap/`` ↔ ``inference/gap/``), and its basename is unique;
- :func:`unexplained_local_imports`: an import inside a function of a heavy
  library or of a janssen module carries a comment saying why it is there.
"""

import ast
import io
import re
import tokenize
from pathlib import Path

#: Top-level names of libraries whose import costs start-up time (each ~0.5–3.5 s over
#: NumPy on two cores, ``python -c "import numpy; import X"``), and the optional extras
#: (absent from a plain install). "arviz" stands for arviz_base, arviz_stats, arviz_plots.
HEAVY_LIBRARIES = ("pymc", "pytensor", "arviz", "matplotlib", "scipy", "numba", "pandas",
                   "nutpie", "distributed", "dask")


def package_folders(setuptools_config: dict) -> dict:
    """``{folder relative to the repository: package}`` from pyproject's setuptools table.

    ``packages`` lists the dotted names; ``package-dir`` maps the top ones onto
    folders (``janssen.models`` → ``models``), so ``janssen.inference.gap`` is
    ``inference/gap``.
    """
    roots = setuptools_config.get("package-dir", {})
    out = {}
    for package in setuptools_config["packages"]:
        root = max((r for r in roots if package == r or package.startswith(r + ".")),
                   key=len, default=None)
        if root is None:
            continue
        rest = package[len(root):].lstrip(".").split(".") if package != root else []
        out["/".join([roots[root], *rest])] = package
    return out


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


# ---------------------------------------------------------------------------
# the tests' layout
# ---------------------------------------------------------------------------


def misplaced_tests(tests_root: Path, mirrored: set, root_tests: set) -> list:
    """Messages for test files outside the mirrored folders, and for repeated basenames.

    Parameters
    ----------
    tests_root : Path
        The ``tests/`` folder.
    mirrored : set of str
        Folders (relative, ``/``-separated) a folder of ``tests/`` may mirror:
        ``tests/<folder>/test_*.py``.
    root_tests : set of str
        Basenames allowed directly in ``tests/``.

    Returns
    -------
    list of str
        One line per misplaced file, then one per basename held by more than one
        file (the test folders are not packages: pytest imports a test file by its
        basename, and a second ``test_x.py`` would be an import-file mismatch).
    """
    out, seen = [], {}
    for path in sorted(tests_root.rglob("test_*.py")):
        rel = path.relative_to(tests_root)
        folder = rel.parent.as_posix()
        seen.setdefault(path.name, []).append(rel.as_posix())
        if folder == ".":
            if path.name not in root_tests:
                out.append(f"tests/{rel.as_posix()}: directly in tests/; move it to the "
                           f"folder of the package it tests ({', '.join(sorted(mirrored))})")
        elif folder not in mirrored:
            out.append(f"tests/{rel.as_posix()}: tests/{folder}/ mirrors no package folder "
                       f"({', '.join(sorted(mirrored))})")
    out += [f"basename {name} held by {', '.join('tests/' + p for p in paths)}"
            for name, paths in sorted(seen.items()) if len(paths) > 1]
    return out


# ---------------------------------------------------------------------------
# function-local imports
# ---------------------------------------------------------------------------


#: A comment that only directs a tool (noqa, type: ignore, pragma, fmt) gives no reason.
_DIRECTIVE = re.compile(r"#\s*(noqa(:\s*[A-Z0-9, ]+)?|type:.*|pragma:.*|fmt:.*)\s*$")


def _comment_lines(text: str) -> tuple[set, set]:
    """``(lines holding a comment, lines holding only a comment)``, 1-based; tool
    directives (:data:`_DIRECTIVE`) do not count as comments."""
    with_comment, code_lines = set(), set()
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT and not _DIRECTIVE.match(tok.string):
            with_comment.add(tok.start[0])
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
                              tokenize.ENDMARKER):
            code_lines.update(range(tok.start[0], tok.end[0] + 1))
    return with_comment, with_comment - code_lines


def local_imports(path: Path) -> list:
    """``[(line, imported name, kind, explained)]`` of every import inside a function.

    ``kind`` is ``"heavy"`` (a top-level name in :data:`HEAVY_LIBRARIES`, or
    ``arviz*``), ``"janssen"`` (``janssen.*`` or relative) or ``"other"``
    (the standard library, NumPy). ``explained``: a comment on the import's
    first line, or a comment-only line just above the first import of its run
    (consecutive import statements of one block, blank lines allowed: the
    groups an import sorter separates share the comment above them).
    """
    text = path.read_text()
    tree = ast.parse(text, filename=str(path))
    with_comment, comment_only = _comment_lines(text)
    run_start = {}  # id(import statement) -> first line of its run of imports
    for node in ast.walk(tree):
        for _, value in ast.iter_fields(node):
            if not isinstance(value, list):
                continue
            head = None
            for stmt in value:
                is_import = isinstance(stmt, (ast.Import, ast.ImportFrom))
                head = (head or stmt.lineno) if is_import else None
                if is_import:
                    run_start[id(stmt)] = head
    out = []

    def kind_of(name: str, level: int) -> str:
        top = name.split(".")[0]
        if level or top == "janssen":
            return "janssen"
        if top in HEAVY_LIBRARIES or top.startswith("arviz"):
            return "heavy"
        return "other"

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            if in_function and isinstance(child, (ast.Import, ast.ImportFrom)):
                if isinstance(child, ast.Import):
                    names = [(a.name, 0) for a in child.names]
                else:
                    source = "." * child.level + (child.module or "")
                    names = ([(source, child.level)] if child.module
                             else [(source + a.name, child.level) for a in child.names])
                explained = (child.lineno in with_comment
                             or run_start[id(child)] - 1 in comment_only)
                for name, level in names:
                    out.append((child.lineno, name, kind_of(name.lstrip("."), level),
                                explained))
            visit(child, in_function or isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return out


def unexplained_local_imports(modules: dict) -> dict:
    """``{module: ["line N: name", ...]}``: heavy or janssen imports inside a function
    without a comment saying why (on the same line, or above its run of imports)."""
    out = {}
    for name, path in modules.items():
        found = [f"line {line}: {what}" for line, what, kind, explained
                 in local_imports(path) if kind != "other" and not explained]
        if found:
            out[name] = found
    return out


# ---------------------------------------------------------------------------
# one meaning per public name
# ---------------------------------------------------------------------------

#: Public names every runnable module may define for itself (``python -m ...``).
ENTRY_POINTS = frozenset({"main"})


def public_names_defined_twice(modules: dict) -> dict:
    """``{name: [modules]}`` of public module-level names (functions, classes,
    assigned names) that more than one module defines; a re-export (an import)
    is not a definition, and :data:`ENTRY_POINTS` are exempt."""
    defined = {}
    for module, path in modules.items():
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names = [node.name]
            elif isinstance(node, ast.Assign):
                names = [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names = [node.target.id]
            else:
                continue
            for name in names:
                if not name.startswith("_") and name not in ENTRY_POINTS:
                    defined.setdefault(name, []).append(module)
    return {name: where for name, where in defined.items() if len(where) > 1}


# ---------------------------------------------------------------------------
# third-party libraries: no private name, no assignment to them
# ---------------------------------------------------------------------------

#: Libraries whose internals the package must not patch nor read: a private name of
#: theirs is free to change in any release, and an assignment to one of their modules
#: or classes changes them for every caller in the process.
THIRD_PARTY = ("pytensor", "pymc", "numba", "arviz", "arviz_base", "arviz_stats",
               "arviz_plots", "xarray", "scipy", "numpy", "nutpie", "pandas")

#: Private attributes of the standard library that the package reads (namedtuple's
#: methods, ``sys._getframe``, ``os._exit``, ``multiprocessing.util._run_finalizers``
#: and a ``ProcessPoolExecutor``'s ``_processes`` for an interrupted run's clean-up):
#: not a third-party library's, outside this rule.
STDLIB_PRIVATE = frozenset({"_replace", "_asdict", "_fields", "_make", "_field_defaults",
                            "_getframe", "_exit", "_run_finalizers", "_processes"})

#: PyMC ``Model`` maps that define its graph: writing into one changes the model under
#: every function already built from it (``pm.set_data``, ``pm.Data`` and
#: ``model.set_initval`` are the public ways to give a model other values).
MODEL_GRAPH_MAPS = frozenset({"rvs_to_values", "values_to_rvs", "rvs_to_transforms",
                              "named_vars", "named_vars_to_dims"})


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _third_party(module: str | None) -> bool:
    return bool(module) and module.split(".")[0] in THIRD_PARTY


def _names_defined(trees) -> set:
    """Every private name the package itself defines (functions, classes, attributes it
    assigns, parameters, keywords of its own calls): reading those is not reading a
    library's."""
    names = set()
    for tree in trees:
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(node.name)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                # ``self._x = ...`` of a janssen class (a third-party target is caught below)
                names.add(node.attr)
            elif isinstance(node, ast.alias):
                names.add((node.asname or node.name).split(".")[0])
    return {n for n in names if _is_private(n)}


def _third_party_bindings(tree) -> dict:
    """``{local name: module}`` of every name an import binds to a third-party module or
    one of its members (``import pytensor.tensor as pt``, ``from pytensor.compile.mode
    import Mode``)."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _third_party(alias.name):
                    local = alias.asname or alias.name.split(".")[0]
                    out[local] = alias.name if alias.asname else alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and _third_party(node.module):
            for alias in node.names:
                out[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    return out


def _root_name(node):
    while isinstance(node, ast.Attribute | ast.Subscript | ast.Call):
        node = node.func if isinstance(node, ast.Call) else node.value
    return node.id if isinstance(node, ast.Name) else None


def third_party_internals(modules: dict) -> list:
    """``["module, line N: what"]`` for every use of a library's internals in ``modules``.

    Found by :mod:`ast` (nothing is imported):

    - a private name (``_x``) imported from, or a private module of, a library of
      :data:`THIRD_PARTY`;
    - a private attribute read or written (``obj._x``, ``getattr(obj, "_x")``) that the
      package does not define itself (so, a library object's);
    - a private name defined in the body of a class whose base is a library's class and
      never read by the package itself (so, there for the library to call: an override
      of its internals);
    - an assignment (``=``, ``+=``, ``del``, ``setattr``) to an attribute of a name bound
      to a library's module or class (``Mode.function_maker = ...``,
      ``core.rewrite_pregrad = ...``);
    - a write into a PyMC model's graph maps (:data:`MODEL_GRAPH_MAPS`):
      ``model.rvs_to_values[rv] = ...``, ``.update``, ``.pop``, ``del``.
    """
    trees = {name: ast.parse(path.read_text(), filename=str(path))
             for name, path in modules.items()}
    ours = _names_defined(trees.values()) - {""}
    read = {node.attr for tree in trees.values() for node in ast.walk(tree)
            if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Load)}
    found = []

    def report(module, node, what):
        found.append(f"{module}, line {node.lineno}: {what}")

    for module, tree in trees.items():
        bound = _third_party_bindings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if _third_party(alias.name) and any(
                            _is_private(p) for p in alias.name.split(".")):
                        report(module, node, f"imports the private module {alias.name}")
            elif isinstance(node, ast.ImportFrom) and node.level == 0 \
                    and _third_party(node.module):
                parts = node.module.split(".")
                for alias in node.names:
                    if _is_private(alias.name) or any(_is_private(p) for p in parts):
                        report(module, node, f"imports {node.module}.{alias.name}")
            elif isinstance(node, ast.Attribute):
                if _is_private(node.attr) and node.attr not in ours \
                        and node.attr not in STDLIB_PRIVATE:
                    report(module, node, f"uses the private attribute .{node.attr}")
                root = _root_name(node)
                if isinstance(node.ctx, ast.Store | ast.Del) and root in bound \
                        and isinstance(node.value, ast.Name | ast.Attribute):
                    report(module, node, f"assigns {ast.unparse(node)} (of {bound[root]})")
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id in ("getattr", "setattr", "delattr", "hasattr") \
                    and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant) \
                    and isinstance(node.args[1].value, str):
                attr = node.args[1].value
                if _is_private(attr) and attr not in ours and attr not in STDLIB_PRIVATE:
                    report(module, node, f"{node.func.id}(..., {attr!r})")
                if node.func.id in ("setattr", "delattr") and _root_name(node.args[0]) in bound:
                    report(module, node, f"{node.func.id} on {ast.unparse(node.args[0])}")
            elif isinstance(node, ast.ClassDef):
                library_bases = [ast.unparse(b) for b in node.bases if _root_name(b) in bound]
                if not library_bases:
                    continue
                for item in node.body:
                    targets = ([item.name] if isinstance(item, ast.FunctionDef) else
                               [t.id for t in getattr(item, "targets", [])
                                if isinstance(t, ast.Name)])
                    for name in targets:
                        # a private name of its own the package reads is its helper; one
                        # it never reads is there for the library to call: an override
                        if _is_private(name) and name not in read:
                            report(module, item, f"class {node.name}({', '.join(library_bases)}) "
                                                 f"overrides the private {name}")
            if isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Store | ast.Del) \
                    and isinstance(node.value, ast.Attribute) \
                    and node.value.attr in MODEL_GRAPH_MAPS:
                report(module, node, f"writes into {ast.unparse(node.value)}")
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr in ("update", "pop", "popitem", "clear", "setdefault",
                                           "__setitem__") \
                    and isinstance(node.func.value, ast.Attribute) \
                    and node.func.value.attr in MODEL_GRAPH_MAPS:
                report(module, node, f"writes into {ast.unparse(node.func.value)}")
    return sorted(set(found), key=lambda s: (s.split(",")[0], int(s.split("line ")[1]
                                                                    .split(":")[0]), s))
