"""Rewritten PyTensor graphs kept on disk: a model compiled once is linked, not rewritten, again.

PyTensor compiles a function in two steps. :class:`~pytensor.compile.maker.FunctionMaker`
rewrites the graph (canonicalisation, specialisation, fusion, in-place): for
the gap's three laws that is ~60 % of the 11 s of compiling, the same ~4 s a
law in every process (cProfile of ``compile_laws``). Then the linker turns the
rewritten graph into code; PyTensor's Numba backend already caches its
kernels on disk. This module caches the first step.

Key
    SHA-256 of the graph *before* rewriting, serialised in a canonical order
    (:func:`graph_key`): the nodes in topological order, each as its Op's
    class and pickle, the positions of its inputs and the types of its
    outputs; constants by type, dtype, shape and bytes; inputs by type, flags
    and, for shared variables, name (not value: a function reads its shared
    variables when called, so one entry serves every dataset of a design);
    the outputs and their borrow flags; the mode's linker and rewrite query;
    the PyTensor flags that steer rewriting (:data:`CONFIG_FLAGS`). It also
    holds :func:`environment_key`, which the cache directory is named
    after: the versions of Python, NumPy, PyTensor, PyMC and Numba, and the
    bytes of every module of janssen (its Ops and graph rewrites). Any code
    change therefore compiles afresh: an entry is never read by other code.

Entry
    The rewritten graph's outputs, pickled with the function's inputs as
    persistent references (:class:`_GraphPickler`), so that loading it plugs
    in the live inputs, shared variables with their own storage. A hit makes
    a ``FunctionGraph`` of those outputs and gives it to ``FunctionMaker`` with
    ``no_fgraph_prep=True``, PyTensor's own path for a graph it has already
    rewritten (``Function.copy``). The in-place nodes are checked again when
    the graph is set up (the ``DestroyHandler`` and the protection of
    immutable inputs): a graph that fails them is compiled afresh.

The same store holds PyMC's rewrite of a model's log density before its
gradient is taken (``rewrite_pregrad``, :func:`_cached_pregrad`), the one
rewrite of a model's compile that does not go through ``FunctionMaker``.

Anything that cannot be keyed (an Op that does not pickle), loaded (a
truncated or foreign file) or stored (a read-only directory) falls back to
the ordinary compile; entries are written whole (temporary file, then
rename) or not at all. Functions with updates (random draws), profiling, or
rewriting cheaper than :data:`MIN_REWRITE_S` bypass the cache.

Scope: while :func:`enable` is on (the ``janssen`` commands that compile, ``fit``,
``gap``, ``sbc`` and ``benchmark``, turn it on, and so do the SBC pool's workers
and the test session; ``JANSSEN_COMPILE_CACHE=0`` keeps it off; a script that
calls the library turns it on with :func:`enable`), functions compiled in this
process go through it;
:func:`disable` restores PyTensor's own ``FunctionMaker``. The directory is
``<user cache>/janssen/graphs-<environment key>`` (``JANSSEN_CACHE_DIR``,
``XDG_CACHE_HOME`` or ``~/.cache``; never in the repository).
"""

import contextlib
import hashlib
import io
import os
import pickle
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from pathlib import Path

import numpy as np
import pytensor
from pytensor.compile.io import In, SymbolicOutput
from pytensor.compile.maker import FunctionMaker
from pytensor.compile.mode import Mode
from pytensor.compile.sharedvalue import SharedVariable
from pytensor.graph.basic import Constant, Variable
from pytensor.graph.fg import FunctionGraph
from pytensor.graph.op import Op
from pytensor.graph.traversal import graph_inputs, io_toposort

__all__ = ["CONFIG_FLAGS", "MIN_REWRITE_S", "MAX_ENTRIES", "KEEP_ENVIRONMENTS", "environment_key",
           "graph_key", "graphs_directory", "enable", "disable", "enabled", "is_enabled",
           "current_directory", "statistics"]

#: PyTensor flags that change what the rewriter makes of a graph.
CONFIG_FLAGS = ("floatX", "cast_policy", "optimizer", "optimizer_excluding",
                "optimizer_including", "optimizer_requiring", "optdb__position_cutoff",
                "optdb__max_use_ratio", "on_opt_error", "compute_test_value", "linker", "mode")

#: Rewriting cheaper than this (s) is not stored: loading an entry costs ~1–10 ms,
#: and the many small functions (a transform, an initial point) would fill the folder.
MIN_REWRITE_S = 0.01

#: Entries kept; beyond it the oldest half (by modification time) is removed at enable.
MAX_ENTRIES = 4000

#: Environment folders (``graphs-<key>``) kept beside the one in use, newest first.
KEEP_ENVIRONMENTS = 4

_FORMAT = 2  # of the stored payload; part of the key

_STATE = {"directory": None, "environment": None}
_STATS = Counter()
_ORIGINAL_MAKER = Mode.function_maker  # the property PyTensor defines
_ORIGINAL_PREGRAD = [None]  # PyMC's rewrite_pregrad, once the cache has been enabled


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def environment_key(package_root=None) -> str:
    """Hex SHA-256 (16 digits) of the library versions and of janssen's source.

    Parameters
    ----------
    package_root : path, optional
        The janssen package (default: this installation's).
    """
    # local: numba and pymc are imported by every compile anyway; only their versions here
    import numba
    import pymc

    root = Path(package_root) if package_root else Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(f"format {_FORMAT} python {sys.version} numpy {np.__version__} "
                            f"pytensor {pytensor.__version__} pymc {pymc.__version__} "
                            f"numba {numba.__version__}".encode())
    for folder in ("", "models", "inference"):
        for file in sorted((root / folder).glob("**/*.py" if folder else "*.py")):
            digest.update(str(file.relative_to(root)).encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()[:16]


def graphs_directory(environment: str) -> Path:
    """``<user cache>/janssen/graphs-<environment>``, beside the stick-slip kernels'
    :func:`janssen.models.kernel_cache.cache_directory`."""
    root = os.environ.get("JANSSEN_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME")
    base = Path(root) if root else Path.home() / ".cache"
    if not os.environ.get("JANSSEN_CACHE_DIR"):
        base = base / "janssen"
    return base / f"graphs-{environment}"


def _constant_token(var) -> str:
    data = var.data
    if isinstance(data, np.ndarray | np.generic | float | int | bool) and \
            not np.asarray(data).dtype.hasobject:
        a = np.ascontiguousarray(data)
        return f"c[{var.type}|{a.dtype.str}|{a.shape}|{_sha(a.tobytes())}]"
    return f"c[{var.type}|{_sha(pickle.dumps(data, protocol=5))}]"


def _value_token(value) -> str:
    """A canonical text of an Op's property (sets sorted; arrays by their bytes)."""
    if isinstance(value, Op):
        return _op_token(value)
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        return f"a[{a.dtype.str}|{a.shape}|{_sha(a.tobytes())}]"
    if value is None or isinstance(value, str | int | float | bool | complex | np.generic):
        return repr(value)
    if isinstance(value, tuple | list):
        return "(" + ",".join(_value_token(v) for v in value) + ")"
    if isinstance(value, Mapping):
        return "{" + ",".join(sorted(f"{_value_token(k)}:{_value_token(v)}"
                                     for k, v in value.items())) + "}"
    if isinstance(value, AbstractSet):
        return "{" + ",".join(sorted(_value_token(v) for v in value)) + "}"
    if isinstance(value, type) or callable(value) and hasattr(value, "__qualname__"):
        # A module-level function or class is its name; a closure or a lambda is not
        # (two closures of one factory share a qualname and differ in their cells):
        # such a graph gets no key and compiles as usual.
        if "<" in value.__qualname__ or getattr(value, "__closure__", None):
            raise TypeError(f"{value.__qualname__}: a local function has no stable key")
        return f"{getattr(value, '__module__', '')}.{value.__qualname__}"
    return f"p[{_sha(pickle.dumps(value, protocol=5))}]"


def _op_token(op) -> str:
    """An Op by its class and ``__props__`` (what PyTensor's own Op equality compares,
    and what its merge rewrite trusts), else by its pickle. Not the pickle always: an
    Op's pickle also holds caches it fills when a graph is compiled (an Elemwise's
    ufunc), so the same Op would key differently before and after its first use."""
    name = f"{type(op).__module__}.{type(op).__qualname__}"
    props = getattr(op, "__props__", None)
    if props is None:
        return f"{name}:{_sha(pickle.dumps(op, protocol=5))}"
    return f"{name}(" + ",".join(f"{p}={_value_token(getattr(op, p))}" for p in props) + ")"


def _query_token(query) -> str:
    """The rewrite query of a mode, with its sets sorted (their order is per process)."""
    if isinstance(query, str) or query is None:
        return repr(query)
    fields = []
    for name in ("include", "require", "exclude"):
        fields.append(f"{name}={sorted(getattr(query, name, ()) or ())}")
    fields.append(f"position_cutoff={getattr(query, 'position_cutoff', None)}")
    subquery = getattr(query, "subquery", None) or {}
    fields.append(f"subquery={sorted((k, _query_token(v)) for k, v in subquery.items())}")
    extra = getattr(query, "extra_rewrites", None) or ()
    fields.append(f"extra={[_sha(pickle.dumps(e)) for e in extra]}")
    return f"{type(query).__qualname__}({', '.join(fields)})"


def _flags_token():
    return [(name, repr(getattr(pytensor.config, name, None))) for name in CONFIG_FLAGS]


def _mode_token(mode) -> str:
    linker = mode.linker
    state = sorted((k, repr(v)) for k, v in vars(linker).items() if k != "fgraph")
    return (f"linker={type(linker).__module__}.{type(linker).__qualname__}{state} "
            f"optimizer={_query_token(mode.provided_optimizer)} flags={_flags_token()}")


def graph_key(inputs, outputs, mode, *, accept_inplace=False, environment="",
              purpose="function") -> str:
    """The cache key of a function: hex SHA-256 of its graph before rewriting.

    Parameters
    ----------
    inputs : list of SymbolicInput
        As ``FunctionMaker`` receives them (shared variables included).
    outputs : list of SymbolicOutput
    mode : Mode or None
        None for a rewrite that is not a compile (:func:`_cached_pregrad`): the
        rewriting flags are keyed then, without a linker.
    accept_inplace : bool
    environment : str
        :func:`environment_key`.
    purpose : str
        What the entry is the result of ("function": ``FunctionMaker``'s rewriting).

    Raises
    ------
    Exception
        If the graph holds something that does not pickle, or a root that is
        neither an input nor a constant (the caller then compiles as usual).
    """
    mode_text = _mode_token(mode) if mode is not None else f"flags={_flags_token()}"
    h = hashlib.sha256(f"{environment} {purpose} inplace={accept_inplace} {mode_text}\n"
                       .encode())
    index = {}
    for k, spec in enumerate(inputs):
        v = spec.variable
        shared = isinstance(v, SharedVariable)
        index[v] = f"i{k}"
        h.update(f"in{k} {v.type} shared={shared} name={v.name if shared else ''} "
                 f"mutable={spec.mutable} borrow={getattr(spec, 'borrow', None)} "
                 f"implicit={spec.implicit}\n"
                 .encode())
    ops = {}
    n = 0
    for node in io_toposort([s.variable for s in inputs], [o.variable for o in outputs]):
        parts = []
        for v in node.inputs:
            if v not in index:
                if not isinstance(v, Constant):
                    raise ValueError(f"root {v} is neither an input nor a constant")
                index[v] = _constant_token(v)
            parts.append(index[v])
        op = node.op
        token = ops.get(id(op))
        if token is None:
            token = ops[id(op)] = _op_token(op)
        h.update(f"{token}({','.join(parts)})".encode())
        for out in node.outputs:
            index[out] = f"v{n}"
            n += 1
            h.update(f"->{out.type}\n".encode())
    for spec in outputs:
        v = spec.variable
        if v not in index:
            if not isinstance(v, Constant):
                raise ValueError(f"output {v} is neither computed nor a constant")
            index[v] = _constant_token(v)
        h.update(f"out {index[v]} borrow={spec.borrow}\n".encode())
    return h.hexdigest()


class _GraphPickler(pickle.Pickler):
    """Pickles a graph with the function's inputs as references (their position)."""

    def __init__(self, file, inputs):
        super().__init__(file, protocol=5)
        self._positions = {id(v): k for k, v in enumerate(inputs)}

    def persistent_id(self, obj):
        return self._positions.get(id(obj))


class _GraphUnpickler(pickle.Unpickler):
    """Loads a graph of :class:`_GraphPickler`, plugging in the live inputs."""

    def __init__(self, file, inputs):
        super().__init__(file)
        self._inputs = inputs

    def persistent_load(self, pid):
        return self._inputs[pid]


def _load(path, variables):
    with open(path, "rb") as f:
        outputs = _GraphUnpickler(f, variables).load()
    # every root of the loaded graph must be a live input or a constant
    live = {id(v) for v in variables}
    for node in io_toposort(variables, outputs):
        for v in node.inputs:
            if v.owner is None and id(v) not in live and not isinstance(v, Constant):
                raise ValueError("a root of the stored graph is not an input")
    return outputs


def _store(path, inputs, outputs):
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    _GraphPickler(buffer, inputs).dump(list(outputs))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buffer.getvalue())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class CachingFunctionMaker(FunctionMaker):
    """``FunctionMaker`` that takes the rewritten graph from the cache when it is there."""

    def __init__(self, inputs, outputs, mode=None, accept_inplace=False, function_class=None,
                 profile=None, on_unused_input=None, fgraph=None, name=None,
                 no_fgraph_prep=False, trust_input=False):
        kw = dict(mode=mode, accept_inplace=accept_inplace, profile=profile,
                  on_unused_input=on_unused_input, name=name, trust_input=trust_input)
        if function_class is not None:
            kw["function_class"] = function_class
        directory = _STATE["directory"]
        single = not isinstance(outputs, list | tuple) and outputs is not None
        specs_in = [self.wrap_in(i) for i in (inputs if isinstance(inputs, list | tuple)
                                              else [inputs])]
        specs_out = [self.wrap_out(o) for o in ([outputs] if single else (outputs or []))]
        if (directory is None or fgraph is not None or no_fgraph_prep or profile
                or not specs_out or any(s.update is not None for s in specs_in)
                or any(s.variable.owner is not None for s in specs_in)):
            _STATS["bypassed"] += 1
            super().__init__(inputs, outputs, fgraph=fgraph, no_fgraph_prep=no_fgraph_prep,
                             **kw)
            return
        resolved = pytensor.compile.mode.get_mode(mode)
        try:
            key = graph_key(specs_in, specs_out, resolved, accept_inplace=accept_inplace,
                            environment=_STATE["environment"])
        except Exception:  # an Op that does not pickle, a free variable: no key
            _STATS["unkeyed"] += 1
            super().__init__(inputs, outputs, **kw)
            return
        path = directory / f"{key}.pkl"
        variables = [s.variable for s in specs_in]
        if path.exists():
            try:
                stored = _load(path, variables)
                graph = FunctionGraph(variables, stored, update_mapping={}, clone=False)
                super().__init__(inputs, outputs, fgraph=graph, no_fgraph_prep=True,
                                 **{**kw, "accept_inplace": True})
                _STATS["hits"] += 1
                return
            except Exception:  # truncated, foreign or invalid: compile afresh
                _STATS["bad_entries"] += 1
        start = time.perf_counter()
        super().__init__(inputs, outputs, **kw)
        _keep(path, self.fgraph.inputs, self.fgraph.outputs, time.perf_counter() - start)


def _keep(path, inputs, outputs, seconds, kind=""):
    """After a miss: count it, and store the rewritten graph if rewriting it took
    :data:`MIN_REWRITE_S` or more. ``kind`` prefixes the statistics ("pregrad_")."""
    _STATS[kind + "misses"] += 1
    if seconds < MIN_REWRITE_S:
        return
    try:
        _store(path, inputs, outputs)
        _STATS[kind + "stores"] += 1
    except Exception:  # read-only or full disk, an unpicklable node: not cached
        _STATS[kind + "store_failures"] += 1


def _caching_maker(self):
    return CachingFunctionMaker


def _cached_pregrad(cost):
    """PyMC's ``rewrite_pregrad`` of a model's ``logp`` through the cache.

    ``Model.logp_dlogp_function`` rewrites the log density (canonicalise,
    stabilise) before it takes the gradient; that is ~0.5 s of each stick-slip
    model's ~1.9 s compile, and the same in every process. The entry is keyed
    like a function's (:func:`graph_key`, with the graph's free roots, the value
    variables and shared data, as its inputs) and holds the rewritten graph,
    which then goes on to ``pytensor.grad`` and the (cached) compile as before.
    """
    directory = _STATE["directory"]
    original = _ORIGINAL_PREGRAD[0]
    if directory is None or not isinstance(cost, Variable):
        return original(cost)
    roots = [v for v in graph_inputs([cost]) if not isinstance(v, Constant)]
    try:
        key = graph_key([In(v) for v in roots], [SymbolicOutput(cost)], None,
                        environment=_STATE["environment"], purpose="pymc.rewrite_pregrad")
    except Exception:  # as for functions: no key, the ordinary rewrite
        _STATS["pregrad_unkeyed"] += 1
        return original(cost)
    path = directory / f"pregrad-{key}.pkl"
    if path.exists():
        try:
            (stored,) = _load(path, roots)
            if stored.type != cost.type:
                raise TypeError("the stored graph has another type")
            _STATS["pregrad_hits"] += 1
            return stored
        except Exception:  # truncated, foreign or invalid: rewrite afresh
            _STATS["pregrad_bad_entries"] += 1
    start = time.perf_counter()
    rewritten = original(cost)
    _keep(path, roots, [rewritten], time.perf_counter() - start, kind="pregrad_")
    return rewritten


def _route_pregrad(on: bool):
    """Point PyMC's model compiler at :func:`_cached_pregrad` (or back at its own)."""
    # local: PyMC is imported by whatever compiles a model; the cache itself needs
    # only PyTensor (its tests compile plain functions)
    import pymc.model.core as core

    if _ORIGINAL_PREGRAD[0] is None:
        _ORIGINAL_PREGRAD[0] = core.rewrite_pregrad
    core.rewrite_pregrad = _cached_pregrad if on else _ORIGINAL_PREGRAD[0]


def _prune(directory: Path):
    """Bound the disk use: at most :data:`MAX_ENTRIES` entries here, and the folders
    of at most :data:`KEEP_ENVIRONMENTS` environments (every edit of janssen's source
    is a new environment, whose folder the old entries can never serve)."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        os.utime(directory)  # in use: the newest environment
        entries = sorted(directory.glob("*.pkl"), key=lambda p: p.stat().st_mtime)
        if len(entries) > MAX_ENTRIES:
            for p in entries[:len(entries) // 2]:
                p.unlink(missing_ok=True)
        if directory.name.startswith("graphs-"):
            others = sorted(directory.parent.glob("graphs-*"), key=lambda p: p.stat().st_mtime)
            for old in others[:-KEEP_ENVIRONMENTS]:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:  # an unwritable cache: compiles are not stored, nothing else changes
        return


def enable(directory=None):
    """Route this process's PyTensor compiles through the cache.

    Parameters
    ----------
    directory : path, optional
        Where entries live (default :func:`graphs_directory` of
        :func:`environment_key`). ``JANSSEN_COMPILE_CACHE=0`` leaves the
        cache off whatever is passed.

    Returns
    -------
    Path or None
        The directory in use, None if the cache stays off.
    """
    if os.environ.get("JANSSEN_COMPILE_CACHE", "1") == "0":
        return None
    if _STATE["environment"] is None:
        _STATE["environment"] = environment_key()
    _STATE["directory"] = Path(directory) if directory else \
        graphs_directory(_STATE["environment"])
    _prune(_STATE["directory"])
    Mode.function_maker = property(_caching_maker)
    _route_pregrad(True)
    return _STATE["directory"]


def disable():
    """PyTensor's own ``FunctionMaker`` again (entries stay on disk)."""
    _STATE["directory"] = None
    Mode.function_maker = _ORIGINAL_MAKER
    if _ORIGINAL_PREGRAD[0] is not None:
        _route_pregrad(False)


def is_enabled() -> bool:
    return _STATE["directory"] is not None


def current_directory():
    """The folder in use, or None when the cache is off (a worker process is given it)."""
    return _STATE["directory"]


@contextlib.contextmanager
def enabled(directory=None):
    """:func:`enable` for a ``with`` block; the previous state afterwards."""
    before = _STATE["directory"]
    enable(directory)
    try:
        yield _STATE["directory"]
    finally:
        if before is None:
            disable()
        else:
            enable(before)


def statistics() -> dict:
    """Counts since the process started: hits, misses, stores, bypassed, unkeyed,
    bad_entries, store_failures of compiled functions, and the same with a
    ``pregrad_`` prefix for PyMC's pre-gradient rewrites (:func:`_cached_pregrad`)."""
    return dict(_STATS)
