"""Write outputs completely or not at all, also when interrupted or racing.

Every file or directory the toolkit writes is first built in a temporary
sibling (``.NAME.PID.XXXX.part``) and renamed into place only when complete, so
an error, Ctrl-C or SIGTERM half-way leaves the previous output or none, never
a partial one:

* :func:`install_signal_handlers` (called by the CLI) turns SIGINT and SIGTERM
  into :class:`Interrupted`, which unwinds through the ``finally`` that
  removes the temporary sibling; and an output is never committed once a
  signal has arrived, even if some library swallowed the exception (PyMC stops
  sampling early on ``KeyboardInterrupt`` and returns the draws so far). If
  the run has not ended :data:`GRACE_S` after the signal, a watchdog removes
  the temporary siblings, ends the pool's workers and exits.
* The swap of a finished directory for the previous one runs with SIGINT and
  SIGTERM blocked and under an exclusive ``flock`` of the parent folder, so two runs
  on one ``--out`` commit one after the other: the last to finish wins, whole.
* A process killed outright (SIGKILL) cannot clean up; its ``.part`` siblings
  are removed by the next run on the same output, once that process is gone.
* :func:`check_output_location` says before any sampling whether the output
  can be written at all (folder missing, not a folder, read-only, full), and an
  ``OSError`` while writing (disk full) is one line, not a traceback.
"""

import contextlib
import errno
import fcntl
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from .errors import InputError

__all__ = ["atomic_file", "atomic_directory", "check_output_location", "Interrupted",
           "install_signal_handlers", "interrupted_message", "report_interrupted",
           "received_signal",
           "OutputError", "MIN_FREE_BYTES", "GRACE_S"]

#: Free space an output location needs before a run starts [bytes]. A fit's
#: folder (posterior NetCDF, summary, figures) is a few MB; with less than this
#: the run would sample for minutes and then fail to write.
MIN_FREE_BYTES = 50 * 2**20

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []  # signals received since install_signal_handlers


class OutputError(InputError):
    """The output location cannot be written (exit status 2, one line)."""


class Interrupted(BaseException):  # noqa: N818 - it is what happened, not an error
    """SIGINT or SIGTERM arrived. A BaseException, not a KeyboardInterrupt,
    so that no library's ``except KeyboardInterrupt`` (PyMC's sampler) swallows it."""

    def __init__(self, signum):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


#: Seconds a signalled run has to unwind before it is ended outright [s]. The
#: exception may be swallowed: raised inside a ctypes callback (Numba compiling)
#: it is only printed, and the run would go on for minutes.
GRACE_S = 20.0

_live_parts: set = set()  # temporary siblings being written, removed if the grace runs out
_swap_lock = threading.Lock()  # the watchdog never ends the process mid-swap
_print_lock = threading.Lock()


def interrupted_message(signum) -> str:
    """The one line printed when a run is interrupted."""
    return (f"janssen: interrupted by {signal.Signals(signum).name}; no output written "
            "(a previous one is unchanged)")


_reported: list = []  # the interrupted line is printed once, by whichever path ends first


def received_signal() -> int | None:
    """The first SIGINT/SIGTERM received since :func:`install_signal_handlers`, or None.

    The handler raises :class:`Interrupted`, but where it fires inside compiled
    code (a Numba dispatcher returning) the exception surfaces as another one
    (``SystemError: ... returned a result with an exception set``); the caller
    then asks this to know that the run was interrupted, not broken.
    """
    return _received[0] if _received else None


def report_interrupted(signum) -> None:
    """Print :func:`interrupted_message` on stderr, once per process.

    The main thread prints it when the run has unwound; the watchdog when the
    grace has run out. Under load both can happen (the unwound run still
    joining its pool's threads at exit when the grace ends): one line, not two.
    """
    with _print_lock:
        if not _reported:
            _reported.append(signum)
            print(interrupted_message(signum), file=sys.stderr, flush=True)


def _watchdog(signum):
    time.sleep(GRACE_S)
    with _swap_lock:
        # multiprocessing (+11 ms, half of `import janssen.inference.cli`, -X importtime)
        # only in a run whose grace has run out
        import multiprocessing

        for child in multiprocessing.active_children():  # sbc --workers: the pool
            child.terminate()
        for part in list(_live_parts):
            shutil.rmtree(part, ignore_errors=True) if part.is_dir() else part.unlink(
                missing_ok=True)
        report_interrupted(signum)
        # os._exit skips atexit, where multiprocessing unlinks the pool's queue
        # semaphores; left registered, its resource tracker would print a "leaked
        # semaphore" warning after the interrupted line. Run those finalizers first.
        try:
            from multiprocessing import util  # as above

            util._run_finalizers(0)
        except Exception:  # the exit must happen whatever the finalizers do
            pass
        sys.stderr.flush()
        os._exit(128 + signum)


def _in_ctypes_callback(frame):
    """True inside llvmlite's object-cache callbacks, where a raised exception is only
    printed ("Exception ignored on calling ctypes callback function") and lost."""
    while frame is not None:
        if frame.f_code.co_name.startswith("_raw_object_cache"):
            return True
        frame = frame.f_back
    return False


def _on_signal(signum, frame):
    _received.append(signum)
    if len(_received) == 1:
        threading.Thread(target=_watchdog, args=(signum,), daemon=True).start()
    if _in_ctypes_callback(frame):
        # deliver it again once the callback has returned (a few ms: it copies bytes)
        threading.Timer(0.05, os.kill, (os.getpid(), signum)).start()
        return
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """Raise :class:`Interrupted` on SIGINT and SIGTERM (main thread only)."""
    _received.clear()
    _reported.clear()
    if threading.current_thread() is threading.main_thread():
        for s in _SIGNALS:
            signal.signal(s, _on_signal)


def _commit_allowed():
    if _received:
        raise Interrupted(_received[0])


@contextlib.contextmanager
def _swap_guard(parent, name):
    """Block SIGINT/SIGTERM and hold a lock on ``parent`` while ``name`` is swapped."""
    main = threading.current_thread() is threading.main_thread()
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS) if main else None
    try:
        # The lock is on the parent folder itself: no lock file to leave behind, and
        # swaps in one folder take milliseconds, so serialising all of them costs nothing.
        fd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            with _swap_lock:
                _commit_allowed()
                yield
        finally:
            os.close(fd)  # releases the lock
    finally:
        if main:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(parent, name):
    """Remove ``.name.PID.*.part`` / ``.old`` siblings left by processes that were killed."""
    for p in parent.glob(f".{glob_escape(name)}.*.*"):
        parts = p.name[len(name) + 2:].split(".")
        if p.suffix not in (".part", ".old") or not parts[0].isdigit():
            continue
        if int(parts[0]) != os.getpid() and not _pid_alive(int(parts[0])):
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()


def glob_escape(text):
    """``text`` with the glob metacharacters ``*?[`` taken literally."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in text)


def _parent(path):
    return path.parent if str(path.parent) else Path(".")


def _output_error(path, err):
    reason = err.strerror or type(err).__name__
    return OutputError(f"cannot write {path}: {reason}")


def check_output_location(path, *, min_free_bytes=MIN_FREE_BYTES) -> None:
    """Raise :class:`OutputError` unless ``path`` can be written (before a run starts).

    ``path`` is the file or folder to create or replace. Its parent must be an
    existing folder in which this process can create an entry (tried, not
    guessed from permission bits, which root ignores), with at least
    ``min_free_bytes`` free; ``path`` itself, if it exists, must not be a file
    where a folder is wanted (the commands check that themselves).
    """
    if path is None:
        return
    path = Path(path)
    parent = _parent(path)
    if not parent.exists():
        raise OutputError(f"cannot write {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: {parent} is not a folder")
    try:
        probe = tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".part",
                                 dir=parent)
        os.rmdir(probe)
    except OSError as err:
        raise _output_error(path, err) from None
    free = shutil.disk_usage(parent).free
    if free < min_free_bytes:
        raise OutputError(f"cannot write {path}: only {free / 2**20:.1f} MB free on its "
                          f"disk (a run needs {min_free_bytes / 2**20:.0f} MB)")


#: errno values of a write that failed for want of room or permission: the user's to fix.
_WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EROFS)


@contextlib.contextmanager
def _write_errors_named(path):
    """Turn a full disk or a lost permission while writing ``path`` into one
    :class:`OutputError` line (any other OSError is a bug and passes through)."""
    try:
        yield
    except OSError as err:
        if err.errno in _WRITE_ERRNOS:
            raise _output_error(path, err) from None
        raise


@contextlib.contextmanager
def atomic_file(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    Examples
    --------
    >>> with atomic_file("out.csv") as tmp:       # doctest: +SKIP
    ...     frame.to_csv(tmp, index=False)
    """
    path = Path(path)
    parent = _parent(path)
    if not parent.exists():
        raise OutputError(f"output folder {parent} does not exist")
    _remove_stale(parent, path.name)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".part",
                                   dir=parent)
    except OSError as err:
        raise _output_error(path, err) from None
    os.close(fd)
    _live_parts.add(Path(tmp))
    try:
        with _write_errors_named(path):
            yield Path(tmp)
        _commit_allowed()
        with _swap_guard(parent, path.name):
            os.replace(tmp, path)
    finally:
        _live_parts.discard(Path(tmp))
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


@contextlib.contextmanager
def atomic_directory(path):
    """Yield a temporary directory beside ``path``; move it to ``path`` on success.

    An existing ``path`` is replaced only once the new one is complete, with
    signals blocked and under the output's lock (see the module docstring).
    """
    path = Path(path)
    parent = _parent(path)
    if not parent.exists():
        raise OutputError(f"output folder {parent} does not exist")
    _remove_stale(parent, path.name)
    prefix = f".{path.name}.{os.getpid()}."
    try:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, suffix=".part", dir=parent))
    except OSError as err:
        raise _output_error(path, err) from None
    _live_parts.add(tmp)
    try:
        with _write_errors_named(path):
            yield tmp
        _commit_allowed()
        with _swap_guard(parent, path.name):
            if path.exists():
                old = Path(tempfile.mkdtemp(prefix=prefix, suffix=".old", dir=parent))
                os.replace(path, old / "previous")
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
    finally:
        _live_parts.discard(tmp)
        shutil.rmtree(tmp, ignore_errors=True)
