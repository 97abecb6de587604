"""Interrupted and hostile runs lose nothing (issue 15).

What is proved here:

* an output folder or file is the previous one or the new one, whole: after an
  exception, a signal (also one a library swallowed), a full disk, and a
  process killed outright (its ``.part`` leftovers go with the next run);
* two runs committing to one ``--out`` at once: every commit is whole;
* an output location that cannot be written (missing folder, a file in the
  way, read-only, full) is one line and exit 2 before any sampling;
* SIGTERM / SIGINT during ``janssen fit --out``, ``gap --out``, ``sbc --out``
  and ``events -o``: exit 128 + signal, one line, the previous output intact;
  and a run that swallows the signal is ended by the watchdog, just as cleanly;
* a worker process killed during ``sbc --workers 2`` is reported, its
  simulation redone in a fresh pool (or recorded as failed if it keeps dying),
  and the run completes.

The signal tests start the real command line (8–20 s each: import, compile).
"""

import errno
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from janssen.data import path as data_path
from janssen.inference import output
from janssen.inference.cli import main
from janssen.inference.output import (
    Interrupted,
    OutputError,
    atomic_directory,
    atomic_file,
    check_output_location,
)
from janssen.inference.validation import calibration as cal

JANSSEN = [sys.executable, "-m", "janssen.inference.cli"]


def previous_output(folder: Path) -> Path:
    """A folder standing for the output of an earlier run (one marker file)."""
    folder.mkdir()
    (folder / "previous.txt").write_text("earlier run\n")
    return folder


def assert_previous_intact(folder: Path):
    assert folder.is_dir(), f"{folder}: the previous output was removed"
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["previous.txt"], f"{folder} holds {names}, not the previous output"
    assert (folder / "previous.txt").read_text() == "earlier run\n"


def leftovers(parent: Path, name: str) -> list:
    """Temporary siblings of ``name``."""
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


# --------------------------------------------------------------------------- atomic outputs

def test_an_error_while_writing_leaves_the_previous_folder(tmp_path):
    out = previous_output(tmp_path / "out")
    with pytest.raises(RuntimeError), atomic_directory(out) as tmp:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("failed half-way")
    assert_previous_intact(out)
    assert leftovers(tmp_path, "out") == []


def test_a_signal_while_writing_leaves_the_previous_folder(tmp_path):
    out = previous_output(tmp_path / "out")
    with pytest.raises(Interrupted), atomic_directory(out) as tmp:
        (tmp / "half.txt").write_text("half")
        raise Interrupted(signal.SIGTERM)
    assert_previous_intact(out)
    assert leftovers(tmp_path, "out") == []


def test_no_commit_after_a_signal_that_a_library_swallowed(tmp_path, monkeypatch):
    """PyMC stops sampling on an interrupt and returns the draws so far: do not write those."""
    monkeypatch.setattr(output, "_received", [])
    monkeypatch.setattr(output, "_watchdog", lambda signum: None)  # it would end pytest
    out = previous_output(tmp_path / "out")
    with pytest.raises(Interrupted), atomic_directory(out) as tmp:
        try:
            output._on_signal(signal.SIGINT, None)
        except Interrupted:
            pass  # swallowed, as `except BaseException: return partial` would
        (tmp / "complete-looking.txt").write_text("partial draws")
    assert_previous_intact(out)
    with pytest.raises(Interrupted), atomic_file(tmp_path / "events.csv") as tmp:
        tmp.write_text("x\n")
    assert not (tmp_path / "events.csv").exists()
    assert leftovers(tmp_path, "out") == [] and leftovers(tmp_path, "events.csv") == []


def test_a_full_disk_while_writing_is_one_line_and_leaves_the_previous_folder(tmp_path):
    out = previous_output(tmp_path / "out")
    with pytest.raises(OutputError) as err, atomic_directory(out) as tmp:
        (tmp / "half.txt").write_text("half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert "No space left on device" in str(err.value) and "\n" not in str(err.value)
    assert_previous_intact(out)
    assert leftovers(tmp_path, "out") == []


def test_leftovers_of_a_killed_process_go_with_the_next_run(tmp_path):
    """SIGKILL runs no cleanup; a dead PID's ``.part`` is removed, a live one's is not."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale = tmp_path / f".out.{dead}.x1y2.part"
    stale.mkdir()
    (stale / "half.txt").write_text("half")
    alive = tmp_path / f".out.{os.getppid()}.x3y4.part"  # a running process's work
    alive.mkdir()
    with atomic_directory(tmp_path / "out") as tmp:
        (tmp / "new.txt").write_text("new")
    assert not stale.exists(), "a dead process's partial folder was kept"
    assert alive.exists(), "a running process's partial folder was removed"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["new.txt"]


_WRITER = """
import sys, time
from janssen.inference.output import atomic_directory
who, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
for i in range(n):
    with atomic_directory(out) as tmp:
        for k in range(20):
            (tmp / f"part{k:02d}.txt").write_text(f"{who} {i}\\n")
"""


def test_two_runs_on_one_out_folder_commit_whole(tmp_path):
    """Two processes commit 200 folders each to one path: no error, and it is one whole commit."""
    out = tmp_path / "out"
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, who, str(out), "200"],
                              stderr=subprocess.PIPE, text=True) for who in ("A", "B")]
    for p in procs:
        assert p.wait() == 0, p.stderr.read()[-2000:]
    contents = {f.read_text() for f in out.iterdir()}
    assert len(list(out.iterdir())) == 20 and len(contents) == 1, contents
    assert leftovers(tmp_path, "out") == []


_SWALLOWS = """
import sys, time
from pathlib import Path
from janssen.inference import output
output.GRACE_S = 1.0
output.install_signal_handlers()
with output.atomic_directory(sys.argv[1]) as tmp:
    (tmp / "half.txt").write_text("half")
    announced = False
    while True:  # a library that swallows every exception, forever
        try:
            if not announced:
                announced = print("writing", flush=True) or True
            time.sleep(0.05)
        except BaseException:
            pass
"""


def test_a_run_that_swallows_the_signal_is_ended_after_the_grace_time(tmp_path):
    out = previous_output(tmp_path / "out")
    proc = subprocess.Popen([sys.executable, "-c", _SWALLOWS, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "writing\n"
    proc.send_signal(signal.SIGTERM)
    start = time.perf_counter()
    _, err = proc.communicate(timeout=60)
    print(f"ended {time.perf_counter() - start:.1f} s after SIGTERM (grace 1 s)")
    assert proc.returncode == 143, (proc.returncode, err)
    assert err.strip() == output.interrupted_message(signal.SIGTERM), err
    assert_previous_intact(out)
    assert leftovers(tmp_path, "out") == []


# --------------------------------------------------------------------------- before sampling

def test_an_output_that_cannot_be_written_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        check_output_location(tmp_path / "missing" / "out")
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="is not a folder"):
        check_output_location(tmp_path / "file" / "out")
    check_output_location(tmp_path / "out")  # fine: nothing raised, nothing left
    assert list(tmp_path.iterdir()) == [tmp_path / "file"]


def test_a_read_only_output_location_is_refused():
    # /proc refuses new entries even to root (chmod would not stop root)
    if not Path("/proc/self").exists():
        pytest.skip("no /proc: no folder that even root cannot write")
    with pytest.raises(OutputError) as err:
        check_output_location("/proc/janssen-out")
    assert "cannot write /proc/janssen-out" in str(err.value), err.value


@pytest.mark.parametrize("argv", [["fit", "--draws", "50", "--tune", "50"],
                                  ["gap", str(data_path("column_velocity_rh.csv")),
                                   str(data_path("slider_rh40.csv"))],
                                  ["sbc", "tripod", "--sims", "2"]],
                         ids=["fit", "gap", "sbc"])
def test_a_full_disk_is_exit_2_in_one_line_before_sampling(argv, tmp_path, monkeypatch,
                                                           capsys):
    import shutil

    from janssen.inference import fitting

    def no_sampling(*a, **k):
        raise AssertionError("sampling started although the output cannot be written")

    monkeypatch.setattr(fitting, "fit", no_sampling)
    monkeypatch.setattr(cal, "run_sbc", no_sampling)
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage",
                        lambda p: type(usage)(usage.total, usage.total - 2**20, 2**20))
    status = main([*argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2, (status, err)
    assert err.count("\n") == 1 and "only 1.0 MB free" in err, err
    assert not (tmp_path / "out").exists()


def test_events_into_an_unwritable_place_is_exit_2_in_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    trace = data_path("traces/trace_50um_s.csv")
    status = main(["events", str(trace), "-o", str(tmp_path / "file" / "events.csv")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, (status, err)


# --------------------------------------------------------------------------- signals, end to end

def _interrupt(argv, out, signum, *, after_s, cwd):
    """Start ``janssen argv``, send ``signum`` after ``after_s``; (status, stderr)."""
    proc = subprocess.Popen([*JANSSEN, *argv], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(after_s)
    assert proc.poll() is None, f"finished before the signal: {proc.communicate()}"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


@pytest.mark.parametrize("command,signum", [
    (["fit", "--draws", "200000", "--tune", "200"], signal.SIGTERM),
    (["gap", str(data_path("column_velocity_rh.csv")), str(data_path("slider_rh40.csv")),
      "--draws", "200000"], signal.SIGINT),
    # 400: 40 simulations ran through in under the 12 s once their compiles were cached
    (["sbc", "tripod", "--sims", "400", "--workers", "2"], signal.SIGTERM),
], ids=["fit-SIGTERM", "gap-SIGINT", "sbc-workers-SIGTERM"])
def test_a_signal_during_a_run_leaves_the_previous_output(command, signum, tmp_path):
    out = previous_output(tmp_path / "out")
    status, err = _interrupt([*command, "--out", str(out)], out, signum, after_s=12,
                             cwd=tmp_path)
    name = signal.Signals(signum).name
    assert status == 128 + signum, f"exit {status}, not {128 + signum}: {err[-2000:]}"
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"janssen: interrupted by {name}"), err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    assert_previous_intact(out)
    assert leftovers(tmp_path, "out") == []


_SURFACES_AS_ANOTHER_ERROR = """
import os, signal, sys, time
from janssen.inference import cli, commands

def broken(args):
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises Interrupted here
    except BaseException:
        pass  # as compiled code does: the exception is lost, another one surfaces
    raise SystemError("CPUDispatcher(<function>) returned a result with an exception set")

commands.COMMANDS["check"] = broken
sys.exit(cli.main(["check", "any.csv"]))
"""


def test_a_signal_that_surfaces_as_another_exception_is_still_an_interruption():
    """Seen in a fresh-clone run: SIGTERM during a fit's Numba call ended as 'internal
    error: SystemError ... returned a result with an exception set', exit 1."""
    proc = subprocess.run([sys.executable, "-c", _SURFACES_AS_ANOTHER_ERROR],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("janssen: interrupted by SIGTERM"), \
        proc.stderr
    assert "internal error" not in proc.stderr


def test_a_signal_during_events_leaves_the_previous_file_or_the_new_one(tmp_path):
    """Events takes a few seconds: whatever moment the signal hits, the file is whole."""
    target = tmp_path / "events.csv"
    trace = str(data_path("traces/trace_0p1um_s.csv"))
    full = subprocess.run([*JANSSEN, "events", trace, "-o", str(tmp_path / "full.csv")],
                          capture_output=True, text=True, timeout=300)
    assert full.returncode == 0, full.stderr
    for after_s in (1.0, 2.5, 4.0):
        target.write_text("earlier run\n")
        proc = subprocess.Popen([*JANSSEN, "events", trace, "-o", str(target)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(after_s)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        text = target.read_text()
        if proc.returncode == 0:
            assert text == (tmp_path / "full.csv").read_text(), "a completed run wrote other rows"
        elif proc.returncode == -signal.SIGTERM:
            pass  # killed while Python started, before janssen's handlers: nothing written yet
        else:
            assert proc.returncode == 143 and "interrupted by SIGTERM" in err, err[-2000:]
            assert text == "earlier run\n", "an interrupted run changed the previous file"
        assert leftovers(tmp_path, "events.csv") == []


# --------------------------------------------------------------------------- killed sbc worker

def _dies_once(task):
    """A simulation whose worker is SIGKILLed the first time it runs task 1."""
    marker = Path(os.environ["JANSSEN_TEST_MARKER"])
    if task.index == 1 and not marker.exists():
        marker.write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)
    if task.index == 2 and os.environ.get("JANSSEN_TEST_ALWAYS_KILL_2"):
        os.kill(os.getpid(), signal.SIGKILL)
    return {"index": task.index, "rejected": {"prior": {}, "data": {}}, "value": task.seed}


def _tasks(n):
    return [cal.Task(designs=("tripod",), index=i, seed=100 + i) for i in range(n)]


def test_a_killed_worker_is_reported_and_its_simulation_redone(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JANSSEN_TEST_MARKER", str(tmp_path / "marker"))
    ticks = []
    records = list(cal._map_local(_tasks(6), 2, lambda: ticks.append(1), simulate=_dies_once))
    assert (tmp_path / "marker").exists(), "the worker was never killed: the test proves nothing"
    assert sorted(r["index"] for r in records) == list(range(6)), records
    assert all(r["value"] == 100 + r["index"] for r in records), records
    assert len(ticks) == 6
    # a broken pool loses every simulation running in it: 1, and 0 if its worker
    # (slow to spawn under load) had not finished it yet
    err = capsys.readouterr().err
    lost = re.search(r"a worker process died running simulation\(s\) ([\d, ]+)", err)
    assert lost and "1" in lost.group(1).replace(" ", "").split(","), err


def test_a_simulation_that_keeps_killing_its_worker_is_recorded_as_failed(tmp_path, monkeypatch,
                                                                          capsys):
    monkeypatch.setenv("JANSSEN_TEST_MARKER", str(tmp_path / "marker"))
    monkeypatch.setenv("JANSSEN_TEST_ALWAYS_KILL_2", "1")
    records = {r["index"]: r for r in cal._map_local(_tasks(5), 2, lambda: None,
                                                      simulate=_dies_once, restarts=2)}
    assert sorted(records) == list(range(5)), records
    assert "worker process died" in records[2]["error"], records[2]
    assert all("error" not in records[i] for i in (0, 1, 3, 4)), records
    err = capsys.readouterr().err
    assert "simulation 2 killed its worker 3 times: recorded as failed" in err, err
    # the run's record of it: counted among the failed simulations of the result
    result = {"failed": {i: r["error"] for i, r in records.items() if "error" in r}}
    assert list(result["failed"]) == [2]


def test_a_closed_pipe_is_not_an_internal_error():
    """`janssen check F | head -1`: the reader of stdout goes away; the command stops
    quietly with 128 + SIGPIPE, not an internal error or Python's "Exception ignored".
    The pipe's read end is closed before the command starts, so every write fails."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "check",
                               str(data_path("column_velocity_rh.csv"))],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 128 + signal.SIGPIPE, proc.stderr
    assert proc.stderr == "", proc.stderr
