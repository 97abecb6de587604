"""Compiled PyTensor functions kept on disk: a function compiled once is loaded, not rewritten.

PyTensor compiles a function in two steps: it rewrites the graph
(canonicalisation, specialisation, fusion, in-place), then the linker turns the
rewritten graph into code (PyTensor's Numba backend caches its kernels on disk).
A model's ``logp, ∇logp`` costs the first step anew in every process, and the
same for every file of one design. :func:`compile_function` keeps the compiled
function itself on disk, through what PyTensor supports for that: a compiled
``Function`` pickles with its rewritten graph, and unpickling it links that
graph again without rewriting it (PyTensor's ``reoptimize_unpickled_function``
flag, off by default). No class or function of PyTensor or PyMC is replaced.

Key
    SHA-256 of the graph *before* rewriting, serialised in a canonical order
    (:func:`graph_key`): the nodes in topological order, each as its Op's
    class and ``__props__`` (else its pickle), the positions of its inputs and
    the types of its outputs; constants by type, dtype, shape and bytes; inputs
    by type and flags; shared variables (``pm.Data``) by name and type, not value
    (a function reads its shared variables when called, so one entry serves
    every dataset of a design); the outputs; the mode's linker and rewrite query;
    the PyTensor flags that steer rewriting (:data:`CONFIG_FLAGS`). It also holds
    :func:`environment_key`, which the cache directory is named after: the
    versions of Python, NumPy, PyTensor, PyMC and Numba, and the bytes of every
    module of janssen (its Ops and graph rewrites). Any code change therefore
    compiles afresh: an entry is never read by other code.

Entry
    The compiled ``Function``, pickled with the graph's shared variables (their
    variable, container and storage) as persistent references
    (:class:`_FunctionPickler`): loading it plugs in the live ones, so that the
    function reads the model's data as a freshly compiled one does.

Anything that cannot be keyed (an Op that does not pickle), loaded (a
truncated or foreign file) or stored (a read-only directory) falls back to
the ordinary compile; entries are written whole (temporary file, then
rename) or not at all. A function with random draws keeps its generators'
updates (the generators are shared variables, referenced like the data): its
caller seeds them (``pymc.pytensorf.reseed_rngs``) before drawing.

Scope: :func:`compile_function` is the compile of the functions janssen builds
itself, the model's ``logp, ∇logp`` (:func:`.unconstrained.logp_dlogp`, through
:func:`compile_derived`: keyed by the log density before its gradient is built, so
that a hit skips building it); PyMC's
own compiles (posterior predictive, log likelihood) are PyMC's. The ``janssen``
commands that compile (``fit``, ``gap``, ``sbc`` and ``benchmark``) turn the
cache on, and so do the SBC pool's workers and the test session;
``JANSSEN_COMPILE_CACHE=0`` keeps it off; a script that calls the library turns
it on with :func:`enable`. The directory is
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
from pymc.pytensorf import compile as pm_compile
from pytensor.compile.io import In, SymbolicOutput
from pytensor.compile.mode import get_default_mode
from pytensor.compile.sharedvalue import SharedVariable
from pytensor.graph.basic import Constant
from pytensor.graph.op import Op
from pytensor.graph.traversal import graph_inputs, io_toposort

__all__ = ["CONFIG_FLAGS", "MIN_REWRITE_S", "MAX_ENTRIES", "KEEP_ENVIRONMENTS", "environment_key",
           "graph_key", "graphs_directory", "compile_function", "compile_derived", "enable",
           "disable", "enabled", "is_enabled", "current_directory", "statistics"]

#: PyTensor flags that change what the rewriter makes of a graph.
CONFIG_FLAGS = ("floatX", "cast_policy", "optimizer", "optimizer_excluding",
                "optimizer_including", "optimizer_requiring", "optdb__position_cutoff",
                "optdb__max_use_ratio", "on_opt_error", "compute_test_value", "linker", "mode")

#: Compiles cheaper than this (s) are not stored: loading an entry costs its linking
#: again, and the many small functions would fill the folder.
MIN_REWRITE_S = 0.01

#: Entries kept; beyond it the oldest half (by modification time) is removed at enable.
MAX_ENTRIES = 4000

#: Environment folders (``graphs-<key>``) kept beside the one in use, newest first.
KEEP_ENVIRONMENTS = 4

_FORMAT = 3  # of the stored payload (3: a pickled Function); part of the key

_STATE = {"directory": None, "environment": None}
_STATS = Counter()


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
        The explicit inputs, then the graph's shared variables (``implicit``).
    outputs : list of SymbolicOutput
    mode : Mode or None
        None keys only the rewriting flags, without a linker.
    accept_inplace : bool
    environment : str
        :func:`environment_key`.
    purpose : str
        What the entry is the result of (:func:`compile_function`: the compile and
        its options).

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


def _shared_refs(shared):
    """``{id(object): (kind, position)}`` of each shared variable, its container, the
    container's storage cell and the value in it: what a compiled function holds of
    them (PyTensor's unpickling checks that each input's container holds the value
    pickled with it: the value is a reference too, so the live one is checked)."""
    refs = {}
    for k, v in enumerate(shared):
        refs[id(v)] = ("variable", k)
        refs[id(v.container)] = ("container", k)
        refs[id(v.container.storage)] = ("storage", k)
        if v.container.storage[0] is not None:
            refs[id(v.container.storage[0])] = ("value", k)
    return refs


class _FunctionPickler(pickle.Pickler):
    """Pickles a compiled function with its shared variables as references (their
    position among the graph's shared variables)."""

    def __init__(self, file, shared):
        super().__init__(file, protocol=5)
        self._refs = _shared_refs(shared)

    def persistent_id(self, obj):
        return self._refs.get(id(obj))


class _FunctionUnpickler(pickle.Unpickler):
    """Loads a function of :class:`_FunctionPickler`, plugging in the live shared
    variables (so that it reads the values they hold when called)."""

    def __init__(self, file, shared):
        super().__init__(file)
        self._shared = shared

    def persistent_load(self, pid):
        kind, k = pid
        v = self._shared[k]
        return {"variable": v, "container": v.container, "storage": v.container.storage,
                "value": v.container.storage[0]}[kind]


def _load(path, shared):
    with open(path, "rb") as f:
        fn = _FunctionUnpickler(f, shared).load()
    if fn is None or not callable(fn):  # PyTensor's unpickle_function flag off
        raise ValueError("the entry did not load as a function")
    return fn


def _store(path, fn, shared):
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    _FunctionPickler(buffer, shared).dump(fn)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buffer.getvalue())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def compile_function(inputs, outputs, **kwargs):
    """``pymc.pytensorf.compile(inputs, outputs, **kwargs)``, from the cache when it is on.

    Parameters
    ----------
    inputs : list of Variable
        The function's explicit inputs.
    outputs : Variable or list of Variable
    **kwargs
        Passed to ``pymc.pytensorf.compile`` (part of the key).

    Returns
    -------
    pytensor.compile.function.types.Function
        The compiled function, loaded from an entry (no rewriting) or compiled and
        stored. Either computes the same, bit for bit (the same rewritten graph).
    """
    single = not isinstance(outputs, list | tuple)
    return _cached(inputs, [outputs] if single else list(outputs), lambda: (inputs, outputs),
                   f"pymc.compile single={single} {sorted(kwargs.items())!r}", kwargs)


def compile_derived(key_inputs, key_outputs, build, *, purpose, **kwargs):
    """The compiled function of the graph ``build()`` returns, keyed by the smaller graph
    it is derived from: on a hit ``build`` is not called.

    Why: the model's ``logp, ∇logp`` (:func:`.unconstrained.logp_dlogp`) is built from
    its log density by PyMC's ``rewrite_pregrad``, ``pytensor.grad`` and the raveling of
    the value variables, which cost 0.5–1 s of CPU a process (measured on the default
    file and ``stickslip.csv``, loaded machine) before a key of the whole graph could even
    be taken. The derivation is deterministic given the log density's graph, the code
    (:func:`environment_key`) and ``purpose`` (which must name everything else it reads,
    such as the value variables' layout), so the log density's graph keys it.

    Parameters
    ----------
    key_inputs : list of Variable
        The explicit inputs of the graph that keys the entry.
    key_outputs : list of Variable
        Its outputs. Every shared variable of the built graph must be one of theirs (an
        entry is not stored otherwise: it could not be plugged into the live data).
    build : callable
        ``() -> (inputs, outputs)`` of the function to compile.
    purpose : str
        What ``build`` does with the keyed graph, and any value it reads besides.
    **kwargs
        Passed to ``pymc.pytensorf.compile`` (part of the key).
    """
    return _cached(list(key_inputs), list(key_outputs), build,
                   f"derived {purpose} {sorted(kwargs.items())!r}", kwargs)


def _shared_of(outputs):
    return [v for v in graph_inputs(outputs) if isinstance(v, SharedVariable)]


def _cached(key_inputs, key_outputs, build, purpose, kwargs):
    """``pymc.pytensorf.compile(*build(), **kwargs)`` through the cache (keyed by the graph
    ``key_inputs → key_outputs``)."""
    directory = _STATE["directory"]
    if directory is None:
        _STATS["bypassed"] += 1
        return pm_compile(*build(), **kwargs)
    try:
        shared = _shared_of(key_outputs)
        specs = [In(v) for v in key_inputs] + [In(v, value=v.container, implicit=True)
                                               for v in shared]
        key = graph_key(specs, [SymbolicOutput(o) for o in key_outputs], get_default_mode(),
                        environment=_STATE["environment"], purpose=purpose)
    except Exception:  # an Op that does not pickle, a free variable, random draws
        _STATS["unkeyed"] += 1
        return pm_compile(*build(), **kwargs)
    path = directory / f"{key}.pkl"
    if path.exists():
        try:
            fn = _load(path, shared)
            _STATS["hits"] += 1
            return fn
        except Exception:  # truncated, foreign or invalid: compile afresh
            _STATS["bad_entries"] += 1
    start = time.perf_counter()
    inputs, outputs = build()
    fn = pm_compile(inputs, outputs, **kwargs)
    _STATS["misses"] += 1
    built = outputs if isinstance(outputs, list | tuple) else [outputs]
    # a shared variable the key does not hold would be pickled by value: not stored
    if time.perf_counter() - start >= MIN_REWRITE_S and \
            {id(v) for v in _shared_of(built)} <= {id(v) for v in shared}:
        try:
            _store(path, fn, shared)
            _STATS["stores"] += 1
        except Exception:  # read-only or full disk, an unpicklable node: not cached
            _STATS["store_failures"] += 1
    return fn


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
    """Turn the cache on for :func:`compile_function` in this process.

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
    return _STATE["directory"]


def disable():
    """Compile without the cache again (entries stay on disk)."""
    _STATE["directory"] = None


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
    """Counts since the process started of :func:`compile_function`'s compiles: hits,
    misses, stores, bypassed (cache off), unkeyed, bad_entries, store_failures."""
    return dict(_STATS)
