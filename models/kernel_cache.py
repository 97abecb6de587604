"""An on-disk cache of the compiled stick-slip loops, keyed on the source they run.

Numba compiles the loops of :mod:`.stick_loops` in ~1–1.5 s per process (4–5 s
of CPU on this shared machine). Numba's own ``cache=True`` cannot be used:
the loops are closures built by ``build_loops(jit)``, whose cache key holds a
pickle of the closure's cells (dispatchers with a fresh random id in every
process, so it never hits), and its invalidation looks only at the timestamp
of the file that defines the function, not at :mod:`.special` or
:mod:`.friction`, whose formulas the loops compile in.

Here the key is the SHA-256 of the source of every module the loops execute
(:data:`SOURCES`) and of the Numba and Python versions: it names the cache
directory (``<user cache>/janssen/numba-<key>``, never inside the repository)
and is the index key of every entry, so an edit of any of those files, or
another Numba, compiles afresh and never loads stale machine code. The entry
also carries the argument types and the CPU (Numba's ``magic_tuple``). A
cache location that cannot be written leaves the loops compiled per process,
as before.

``JANSSEN_CACHE_DIR`` overrides the user cache directory (``XDG_CACHE_HOME``,
else ``~/.cache``); ``JANSSEN_KERNEL_CACHE=0`` turns the cache off.
"""

import hashlib
import os
import sys
from pathlib import Path

__all__ = ["SOURCES", "source_key", "cache_directory", "enable_source_keyed_cache"]

#: The modules whose code the compiled loops run (the loops, log exprel and its
#: derivatives, α); their bytes are the cache key.
SOURCES = ("stick_loops.py", "special.py", "friction.py")


def source_key(directory=None) -> str:
    """Hex SHA-256 (16 digits) of :data:`SOURCES` (in ``directory``, by default this
    package's) and the Numba and Python versions."""
    # local: Numba (+0.4–0.6 s) only when kernels are cached; janssen.models stays NumPy-only
    import numba

    here = Path(directory) if directory is not None else Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    digest.update(f"numba {numba.__version__} python {sys.version}".encode())
    return digest.hexdigest()[:16]


def cache_directory(key: str) -> Path:
    """``<user cache>/janssen/numba-<key>``: ``JANSSEN_CACHE_DIR``, ``XDG_CACHE_HOME``
    or ``~/.cache`` as the user cache."""
    root = os.environ.get("JANSSEN_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME")
    base = Path(root) if root else Path.home() / ".cache"
    if not os.environ.get("JANSSEN_CACHE_DIR"):
        base = base / "janssen"
    return base / f"numba-{key}"


def _cache_class(directory: Path, key: str, name: str):
    """A Numba cache class that stores in ``directory`` and keys every entry on ``key``
    and ``name`` (closures built by one factory share a qualname, so the name keeps
    them apart: the column's and the slider's row drivers have the same signature)."""
    # local: Numba (+0.4–0.6 s) only when kernels are cached; janssen.models stays NumPy-only
    from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator

    class SourceKeyedLocator(_CacheLocator):
        def __init__(self, py_func, py_file):
            self._py_func, self._py_file = py_func, py_file

        def ensure_cache_path(self):
            directory.mkdir(parents=True, exist_ok=True)

        def get_cache_path(self):
            return str(directory)

        def get_source_stamp(self):
            return key

        def get_disambiguator(self):
            return f"{name}-{key[:8]}"

        @classmethod
        def from_function(cls, py_func, py_file):
            return cls(py_func, py_file)

    class SourceKeyedImpl(CompileResultCacheImpl):
        _locator_classes = [SourceKeyedLocator]

    class SourceKeyedCache(FunctionCache):
        _impl_class = SourceKeyedImpl

        def _index_key(self, sig, codegen):
            # Not the closure's pickled cells (new random ids in every process): the
            # source key, which covers everything the closure's code can call.
            return (sig, codegen.magic_tuple(), key, name)

    return SourceKeyedCache


def enable_source_keyed_cache(dispatchers: dict) -> Path | None:
    """Give each Numba dispatcher of ``{name: dispatcher}`` the source-keyed on-disk
    cache (entries named ``name``).

    Returns the cache directory, or None (dispatchers left uncached) when the
    cache is turned off or its directory cannot be created or written.
    """
    if os.environ.get("JANSSEN_KERNEL_CACHE", "1") == "0":
        return None
    key = source_key()
    directory = cache_directory(key)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if not os.access(directory, os.W_OK):
            return None
    except OSError:
        return None
    for name, dispatcher in dispatchers.items():
        dispatcher._cache = _cache_class(directory, key, name)(dispatcher.py_func)
    return directory
