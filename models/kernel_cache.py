"""Where Numba's on-disk cache keeps the compiled stick-slip loops, and why there.

Numba compiles the loops of :mod:`.stick_loops` in ~1–1.5 s per process (4–5 s
of CPU on this shared machine). They are module-level functions compiled with
Numba's public ``cache=True``, which stores their machine code in
``NUMBA_CACHE_DIR`` when that is set (else beside the source, in a
``__pycache__`` of the installed package: inside the repository for an
editable install, which :func:`.stick_loops.loops` never uses).

Numba's cache is invalidated by the timestamp and size of the file that
defines a function, not of the files whose functions it calls: the loops
compile in :mod:`.special` (``log exprel`` and its derivatives) and
:mod:`.friction` (α). So the directory janssen chooses is named after the
SHA-256 of the source of every module the loops execute (:data:`SOURCES`) and
of the Python version: ``<user cache>/janssen/numba-<key>``, beside the compiled
graphs of :mod:`janssen.inference.compile_cache`, never inside the repository.
An edit of any of those files, or another Python, compiles afresh and never
loads stale machine code; Numba's own index records its version and the CPU.

``JANSSEN_CACHE_DIR`` overrides the user cache directory (``XDG_CACHE_HOME``,
else ``~/.cache``); ``JANSSEN_KERNEL_CACHE=0`` turns the cache off. A
``NUMBA_CACHE_DIR`` set by the user is kept as it is (Numba's cache for every
library in the process): there an edit of :mod:`.special` or :mod:`.friction`
alone is not seen by Numba until :mod:`.stick_loops` changes too or the folder
is emptied.
"""

import hashlib
import os
import sys
from pathlib import Path

__all__ = ["SOURCES", "source_key", "cache_directory", "use_cache_directory"]

#: The modules whose code the compiled loops run (the loops, log exprel and its
#: derivatives, α); their bytes are the cache key.
SOURCES = ("stick_loops.py", "special.py", "friction.py")


def source_key(directory=None) -> str:
    """Hex SHA-256 (16 digits) of :data:`SOURCES` (in ``directory``, by default this
    package's) and the Python version (Numba's index carries Numba's own)."""
    here = Path(directory) if directory is not None else Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    digest.update(f"python {sys.version}".encode())
    return digest.hexdigest()[:16]


def cache_directory(key: str) -> Path:
    """``<user cache>/janssen/numba-<key>``: ``JANSSEN_CACHE_DIR``, ``XDG_CACHE_HOME``
    or ``~/.cache`` as the user cache."""
    root = os.environ.get("JANSSEN_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME")
    base = Path(root) if root else Path.home() / ".cache"
    if not os.environ.get("JANSSEN_CACHE_DIR"):
        base = base / "janssen"
    return base / f"numba-{key}"


def use_cache_directory() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to :func:`cache_directory` unless the user has set it;
    return the directory Numba's cache is to use.

    Returns None (the loops compiled in each process, nothing written) when the
    cache is turned off (``JANSSEN_KERNEL_CACHE=0``) or janssen's directory cannot
    be created or written. Call it before Numba is imported: Numba reads the
    variable with the rest of its configuration.
    """
    if os.environ.get("JANSSEN_KERNEL_CACHE", "1") == "0":
        return None
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    directory = cache_directory(source_key())
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if not os.access(directory, os.W_OK):
            return None
    except OSError:
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(directory)
    return str(directory)
