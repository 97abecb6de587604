"""Read the experiments' CSV files, name their scene and check every cell.

DESIGN.md §3: a file's header decides its scene (column, slider, stickslip,
static, trace); the scene decides which columns are required, which are
optional and which defaults are filled. Every rule a user's file can break is
reported as one :class:`~.errors.InputError` line naming the file, the row
(the file's own line number: the header of a file without leading comments is
row 1, its first data row is row 2) and the column.

Reading is vectorised so that a raw force-probe trace of 10⁶ rows loads in
about a second: pandas' C parser reads the numbers, NumPy finds the first bad
row, and only a file that fails is read again cell by cell to say where.
"""

import csv
import io
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError

__all__ = ["SceneSpec", "SCENES", "SCENE_NAMES", "LABEL_COLUMNS", "TEXT_COLUMNS", "Dataset",
           "load_dataset", "load_datasets", "sniff_kind"]

SCENE_NAMES = ("column", "slider", "stickslip", "static", "trace")
# A free label any file may carry (the tripod design numbers its trials, and
# ``janssen simulate`` copies a design's columns into its output); kept as text.
LABEL_COLUMNS = ("trial",)
TEXT_COLUMNS = frozenset({"regime", "friction", *LABEL_COLUMNS})
REGIMES = ("stick-slip", "steady")

# Columns a steady-sliding row of a stickslip file may leave empty (simulate
# writes these rows with an empty force_max_N, DESIGN.md §6).
_EMPTY_WHEN_STEADY = frozenset({"force_max_N", "t_stick_s", "force_max_sd_N"})

_NAN_WORDS = ("nan", "NaN", "NAN")
_SKIP_LINE = re.compile(r"^[^\S\n]*(?:#|$)", re.M)   # blank or comment line
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:inf|infinity|nan)",
                     re.IGNORECASE)


@dataclass(frozen=True)
class SceneSpec:
    """The columns of one kind of file.

    Attributes
    ----------
    kind : str
        ``column``, ``slider``, ``stickslip``, ``tripod``, ``static_janssen``
        or ``trace``.
    scene : str
        The scene the kind belongs to (both ``tripod`` and ``static_janssen``
        are the ``static`` scene).
    required : tuple of tuple of str
        Alternative sets of required columns; a header must hold one set
        (the slider gives ``mu`` or ``friction_force_N`` with
        ``normal_force_N``).
    optional : tuple of str
        Columns that may be present (besides :data:`LABEL_COLUMNS`, which
        every kind accepts).
    defaults : tuple of (str, value)
        Columns added with this value when absent.
    """

    kind: str
    scene: str
    required: tuple
    optional: tuple = ()
    defaults: tuple = ()

    @property
    def columns(self) -> tuple:
        """Every column a file of this kind may hold, required ones first."""
        seen = dict.fromkeys(c for alternative in self.required for c in alternative)
        return tuple(seen) + tuple(c for c in (*self.optional, *LABEL_COLUMNS) if c not in seen)

    def describe(self) -> str:
        """What the header needs, in words (for error messages)."""
        sets = [", ".join(alternative) for alternative in self.required]
        text = " or ".join(f"({s})" for s in sets) if len(sets) > 1 else sets[0]
        return text + (" (friction = static)" if self.kind == "static_janssen" else "")


SCENES = {
    "column": SceneSpec(
        kind="column", scene="column", required=(("height_mm", "force_N"),),
        optional=("direction", "velocity_um_s", "rh_pct", "force_sd_N"),
        defaults=(("direction", 1.0),)),
    "slider": SceneSpec(
        kind="slider", scene="slider",
        required=(("velocity_um_s", "mu"), ("velocity_um_s", "friction_force_N", "normal_force_N")),
        optional=("rh_pct",)),
    "stickslip": SceneSpec(
        kind="stickslip", scene="stickslip",
        required=(("velocity_um_s", "force_max_N", "force_min_N"),),
        optional=("height_mm", "rh_pct", "t_stick_s", "regime", "force_max_sd_N"),
        defaults=(("regime", "stick-slip"),)),
    "tripod": SceneSpec(kind="tripod", scene="static", required=(("tilt_deg",),)),
    "static_janssen": SceneSpec(
        kind="static_janssen", scene="static", required=(("height_mm", "force_N", "friction"),),
        optional=("direction", "force_sd_N"), defaults=(("direction", -1.0),)),
    "trace": SceneSpec(
        kind="trace", scene="trace", required=(("time_s", "force_N"),),
        optional=("velocity_um_s", "rh_pct", "height_mm", "displacement_um")),
}
"""File kinds by name; :attr:`SceneSpec.scene` maps each kind to its scene."""

_KNOWN = {c.lower(): c for spec in SCENES.values() for c in spec.columns}


@dataclass(frozen=True, eq=False)
class Dataset:
    """One checked CSV file.

    Attributes
    ----------
    path : Path
        The file read.
    scene : str
        One of :data:`SCENE_NAMES`.
    kind : str
        A key of :data:`SCENES` (``tripod`` or ``static_janssen`` for the
        static scene, else the scene's name).
    frame : pandas.DataFrame
        The data under canonical column names: numbers as float64, ``regime``
        and ``friction`` as lower-case strings, ``trial`` as given; defaults filled (``direction``
        +1 for a column, −1 for static Janssen; ``regime`` ``stick-slip``) and
        a slider's ``mu`` computed from ``friction_force_N / normal_force_N``
        when given that way. Empty cells allowed on steady rows are NaN.
    rows : numpy.ndarray
        The file's line number of each row of ``frame`` (for error messages).
    """

    path: Path
    scene: str
    kind: str
    frame: pd.DataFrame = field(repr=False)
    rows: np.ndarray = field(repr=False)

    @property
    def n_rows(self) -> int:
        """Number of data rows."""
        return len(self.frame)

    @property
    def columns(self) -> tuple:
        """Column names of :attr:`frame`."""
        return tuple(self.frame.columns)

    def has(self, column: str) -> bool:
        """Whether the data hold ``column`` (given or filled by default)."""
        return column in self.frame.columns

    def varies(self, column: str) -> bool:
        """Whether ``column`` exists and holds more than one distinct value.

        The scenes use this to decide which slopes the data inform: a column
        dataset at one velocity has no b, one at one RH no humidity slope.
        """
        return self.has(column) and self.frame[column].nunique(dropna=True) > 1

    def values(self, column: str) -> np.ndarray:
        """The values of ``column`` as a NumPy array."""
        return self.frame[column].to_numpy()


def load_dataset(path, *, expect=None) -> Dataset:
    """Read one CSV file, detect its scene and check every cell.

    Parameters
    ----------
    path : str or Path
        The CSV file: comma-separated, UTF-8 (a BOM is fine), a header line
        of column names, then one row per measurement. Lines starting with
        ``#`` and blank lines are skipped; cells and names may carry
        surrounding spaces; column names are matched ignoring case.
    expect : str or iterable of str, optional
        Scene or kind names the caller accepts (e.g. ``"trace"`` for
        ``janssen events``); a file of another kind is an error.

    Returns
    -------
    Dataset

    Raises
    ------
    InputError
        For any rule the file breaks, with the file, row and column.
    """
    path = Path(path)
    text = _read_text(path)
    header_row, header_line, body, rows = _split(path, text)
    names = _parse_header(path, header_line, header_row)
    spec = _detect(path, names, header_row)
    if expect is not None:
        wanted = {expect} if isinstance(expect, str) else set(expect)
        if not wanted & {spec.scene, spec.kind}:
            raise InputError(f"this is a {_label(spec)} file; expected "
                             f"{' or '.join(sorted(wanted))}", file=path)
    frame = _parse_body(path, names, body, rows)
    frame = _check(path, spec, frame, body, rows)
    return Dataset(path=path, scene=spec.scene, kind=spec.kind, frame=frame, rows=rows)


def sniff_kind(path) -> str:
    """The kind of a file (``column``, ``trace``...) from its header alone.

    Raises the same :class:`InputError` as :func:`load_dataset` for an
    unreadable file or header; the body is not read.
    """
    path = Path(path)
    text = _read_text(path)
    header_row, header_line, _, _ = _split(path, text)
    return _detect(path, _parse_header(path, header_line, header_row), header_row).kind


def load_datasets(paths: Iterable, *, expect=None) -> list:
    """Read several files with :func:`load_dataset`; the first bad one raises."""
    return [load_dataset(p, expect=expect) for p in paths]


# --------------------------------------------------------------------- reading

def _read_text(path: Path) -> str:
    if not path.exists():
        raise InputError("file not found", file=path)
    if path.is_dir():
        raise InputError("is a directory, expected a CSV file", file=path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot be read ({err.strerror or err})", file=path) from None
    if not data.strip():
        raise InputError("the file is empty", file=path)
    if b"\x00" in data:
        row = data[: data.index(b"\x00")].count(b"\n") + 1
        raise InputError("holds NUL bytes: not a UTF-8 CSV text file (a spreadsheet or "
                         "UTF-16 file? export it as CSV UTF-8)", file=path, row=row)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        row = data[: err.start].count(b"\n") + 1
        raise InputError(f"is not UTF-8 text (byte 0x{data[err.start]:02x}); save it as "
                         "CSV UTF-8", file=path, row=row) from None
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def _split(path, text):
    """Header line number and text; data text (comments dropped) and line numbers."""
    start, row = 0, 1
    while True:
        end = text.find("\n", start)
        line = text[start:] if end < 0 else text[start:end]
        if not _SKIP_LINE.match(line):
            break
        if end < 0:
            raise InputError("the file is empty (no header, only comments or blank lines)",
                             file=path)
        start, row = end + 1, row + 1
    body = "" if end < 0 else text[end + 1:].rstrip()
    if not body:
        raise InputError("has a header but no data rows", file=path, row=row)
    if _SKIP_LINE.search(body):
        kept = [(i, s) for i, s in enumerate(body.split("\n")) if not _SKIP_LINE.match(s)]
        rows = row + 1 + np.array([i for i, _ in kept], dtype=np.int64)
        body = "\n".join(s for _, s in kept)
        if not body:
            raise InputError("has a header but no data rows", file=path, row=row)
    else:
        rows = np.arange(row + 1, row + 2 + body.count("\n"), dtype=np.int64)
    return row, line, body, rows


def _parse_header(path, line, row) -> list:
    try:
        fields = next(csv.reader([line], strict=True, skipinitialspace=True))
    except csv.Error as err:
        raise InputError(f"the header is not valid CSV ({err})", file=path, row=row) from None
    fields = [f.strip().lstrip("\ufeff").strip() for f in fields]
    for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
        if any(sep in f for f in fields):
            raise InputError(f"the header is separated by {name}; use commas", file=path,
                             row=row)
    if len(fields) == 1 and " " in fields[0]:
        raise InputError("the header is separated by spaces; use commas", file=path, row=row)
    names = []
    for i, f in enumerate(fields):
        if not f:
            raise InputError(f"header field {i + 1} is empty (a stray comma?)", file=path,
                             row=row)
        name = _KNOWN.get(f.lower(), f)
        if name in names:
            raise InputError(f"duplicated column (fields {names.index(name) + 1} and {i + 1})",
                             file=path, row=row, column=name)
        names.append(name)
    return names


def _label(spec) -> str:
    return {"static_janssen": "static Janssen"}.get(spec.kind, spec.kind)


def _detect(path, names, row) -> SceneSpec:
    """The kind whose required columns the header holds (DESIGN.md §3)."""
    have = set(names)
    if "friction" in have:
        candidates = ["static_janssen"]
    elif "time_s" in have:
        candidates = ["trace"]
    else:
        candidates = [k for k in ("column", "slider", "stickslip", "tripod")
                      if any(have.issuperset(a) for a in SCENES[k].required)]
    fits = [k for k in candidates if any(have.issuperset(a) for a in SCENES[k].required)]
    needs = "; ".join(f"a {_label(s)} file needs {s.describe()}" for s in SCENES.values())
    if len(fits) > 1:
        raise InputError(f"the header fits several scenes ({', '.join(fits)}); drop the "
                         f"columns of all but one: {needs}", file=path, row=row)
    if not fits:
        # the nearest alternative: fewest unknown columns, then most required
        # columns present, then fewest missing
        scored = sorted((-len(have - set(SCENES[k].columns)), len(have & set(a)),
                         -len(set(a) - have), k, a)
                        for k in candidates or SCENES for a in SCENES[k].required
                        if have & set(a))
        if scored and (len(scored) < 2 or scored[-2][:3] < scored[-1][:3]):
            spec = SCENES[scored[-1][3]]
            missing = [c for c in scored[-1][4] if c not in have]
            word = "column" if len(missing) == 1 else "columns"
            raise InputError(f"missing required {word} {', '.join(missing)} for a "
                             f"{_label(spec)} file (it needs {spec.describe()})",
                             file=path, row=row, column=missing[0])
        raise InputError(f"cannot tell the scene from the columns ({', '.join(names)}): "
                         f"{needs}", file=path, row=row)
    spec = SCENES[fits[0]]
    for name in names:
        if name not in spec.columns:
            raise InputError(f"unknown column for a {_label(spec)} file; known columns: "
                             f"{', '.join(spec.columns)}", file=path, row=row, column=name)
    if spec.kind == "slider" and "mu" in have and have & {"friction_force_N", "normal_force_N"}:
        raise InputError("give either mu or friction_force_N with normal_force_N, not both",
                         file=path, row=row, column="mu")
    return spec


def _parse_body(path, names, body, rows) -> pd.DataFrame:
    """The data as a frame of float64 (text columns as str), every row checked."""
    ncol = len(names)
    if '"' in body:
        cells = _tokenize(path, body, rows)
        counts = np.fromiter(map(len, cells), dtype=np.int64, count=len(cells))
    else:
        cells = None
        raw = np.frombuffer((body + "\n").encode("utf-8"), dtype=np.uint8)
        ends = np.flatnonzero(raw == ord("\n"))
        counts = np.diff(np.searchsorted(np.flatnonzero(raw == ord(",")), ends), prepend=0) + 1
    bad = np.flatnonzero(counts != ncol)
    if bad.size:
        i, n = bad[0], int(counts[bad[0]])
        line = body.split("\n")[i]
        hint = next((f" (fields separated by '{s}'? use commas)" for s in ";\t|"
                     if s in line), "")
        raise InputError(f"has {n} field{'s' * (n != 1)}, the header has {ncol}{hint}",
                         file=path, row=int(rows[i]), column=names[n] if n < ncol else None)

    dtypes = {name: (str if name in TEXT_COLUMNS else np.float64) for name in names}
    if cells is None:
        try:
            frame = pd.read_csv(io.StringIO(body), header=None, names=names, dtype=dtypes,
                                keep_default_na=False, na_values=["", *_NAN_WORDS],
                                skipinitialspace=True, skip_blank_lines=False, engine="c")
            if len(frame) == len(rows):
                return frame
        except Exception:  # any parser failure: read again to say where
            pass
        try:
            text = pd.read_csv(io.StringIO(body), header=None, names=names, dtype=str,
                               keep_default_na=False, na_filter=False, skip_blank_lines=False,
                               engine="c")
        except Exception as err:  # a user's file must never give a traceback
            raise InputError(f"cannot be read as CSV ({_first_line(err)})", file=path) from None
        if len(text) != len(rows):
            raise InputError("cannot be read as CSV (rows were lost while parsing)", file=path)
    else:
        text = pd.DataFrame(cells, columns=names, dtype=object)
    return pd.DataFrame({name: text[name].str.strip() if name in TEXT_COLUMNS
                         else _numbers(path, name, text[name], rows) for name in names})


def _tokenize(path, body, rows) -> list:
    """Cells of a file with quoted fields, by the csv module (slow, exact)."""
    lines = body.split("\n")
    reader = csv.reader(lines, strict=True, skipinitialspace=True)
    cells = []
    for i in range(len(lines)):
        try:
            fields = next(reader)
        except csv.Error as err:
            raise InputError(f"malformed quoting ({err})", file=path, row=int(rows[i])) from None
        if reader.line_num != i + 1:
            raise InputError("a quoted field runs past the end of the line", file=path,
                             row=int(rows[i]))
        cells.append(fields)
    return cells


def _numbers(path, name, strings: pd.Series, rows) -> np.ndarray:
    """Float64 values of a text column; a cell that is not a number is an error."""
    stripped = strings.astype(str).str.strip()
    values = pd.to_numeric(stripped, errors="coerce").to_numpy(dtype=np.float64)
    suspect = np.flatnonzero(np.isnan(values))
    if suspect.size:
        words = stripped.iloc[suspect]
        ok = (words == "") | words.isin(_NAN_WORDS)
        bad = suspect[~ok.to_numpy()]
        for i in bad:
            cell = stripped.iloc[i]
            if not _NUMBER.fullmatch(cell):
                hint = next((f"; fields separated by '{s}'? use commas" for s in ";\t|"
                             if s in cell), "")
                raise InputError(f"'{cell}' is not a number{hint}", file=path,
                                 row=int(rows[i]), column=name)
            values[i] = float(cell)
    return values


def _first_line(err) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


# -------------------------------------------------------------------- checking

_FORCE_HIGH = (lambda v: v > 1e4,
               "force {v:g} N is implausibly large: looks like millinewtons, expected newtons")
_POSITIVE_FORCE = (lambda v: v <= 0, "force {v:g} N is not positive")
_POSITIVE_SD = (lambda v: v <= 0, "standard deviation {v:g} N is not positive")

# Per-cell rules, applied to finite values in this order: (bad, message).
_RULES = {
    "height_mm": [
        (lambda v: v <= 0, "height {v:g} mm is not positive"),
        (lambda v: v < 1, "height {v:g} mm is implausibly small: looks like metres, "
                          "expected millimetres"),
        (lambda v: v > 5000, "height {v:g} mm is implausibly large: looks like micrometres, "
                             "expected millimetres")],
    "force_N": [_POSITIVE_FORCE, _FORCE_HIGH],
    "force_max_N": [_POSITIVE_FORCE, _FORCE_HIGH],
    "force_min_N": [_POSITIVE_FORCE, _FORCE_HIGH],
    "friction_force_N": [_POSITIVE_FORCE, _FORCE_HIGH],
    "normal_force_N": [_POSITIVE_FORCE, _FORCE_HIGH],
    "force_sd_N": [_POSITIVE_SD, _FORCE_HIGH],
    "force_max_sd_N": [_POSITIVE_SD, _FORCE_HIGH],
    "velocity_um_s": [
        (lambda v: v <= 0, "velocity {v:g} µm/s is not positive"),
        (lambda v: v < 1e-4, "velocity {v:g} µm/s is implausibly slow (below 0.1 nm/s): "
                             "looks like metres per second, expected µm/s"),
        (lambda v: v > 1e5, "velocity {v:g} µm/s is implausibly fast (over 10 cm/s): "
                            "looks like nm/s, expected µm/s")],
    "rh_pct": [(lambda v: (v < 0) | (v > 100),
                "relative humidity {v:g} % is outside [0, 100]")],
    "direction": [(lambda v: (v != 1) & (v != -1), "direction {v:g} is not +1 or -1")],
    "tilt_deg": [(lambda v: (v <= 0) | (v >= 90), "tilt {v:g}° is outside (0, 90) degrees")],
    "mu": [(lambda v: (v <= 0) | (v >= 2), "friction coefficient {v:g} is outside (0, 2)")],
    "t_stick_s": [(lambda v: v <= 0, "stick time {v:g} s is not positive")],
}


def _check(path, spec, frame, body, rows) -> pd.DataFrame:
    """Apply every rule of DESIGN.md §3; return the frame with defaults filled."""
    def fail(i, column, message):
        raise InputError(message, file=path, row=int(rows[i]), column=column)

    steady = np.zeros(len(frame), dtype=bool)
    if "regime" in frame:
        regime = frame["regime"].fillna("").str.strip().str.lower()
        regime = regime.replace({"stickslip": "stick-slip", "stick_slip": "stick-slip",
                                 "stick slip": "stick-slip"})
        bad = np.flatnonzero(~regime.isin(REGIMES).to_numpy())
        if bad.size:
            fail(bad[0], "regime", f"regime '{regime.iloc[bad[0]]}' is not one of "
                                   f"{', '.join(REGIMES)}")
        frame["regime"] = regime
        steady = (regime == "steady").to_numpy()
    if "friction" in frame:
        friction = frame["friction"].fillna("").str.strip().str.lower()
        bad = np.flatnonzero((friction != "static").to_numpy())
        if bad.size:
            fail(bad[0], "friction", f"friction '{friction.iloc[bad[0]]}' is not 'static' "
                                     "(a static Janssen file)")
        frame["friction"] = friction

    for name in LABEL_COLUMNS:
        if name in frame:
            frame[name] = frame[name].fillna("").str.strip()
    required = {c for a in spec.required for c in a}
    for name in frame.columns:
        if name in TEXT_COLUMNS:
            continue
        v = frame[name].to_numpy()
        allowed = steady if name in _EMPTY_WHEN_STEADY else False
        bad = np.flatnonzero(~np.isfinite(v) & ~(np.isnan(v) & allowed))
        if bad.size:
            fail(bad[0], name, _not_finite(body, list(frame.columns).index(name), bad[0],
                                           name in required))
        for rule, message in _RULES.get(name, ()):
            with np.errstate(invalid="ignore"):
                bad = np.flatnonzero(rule(v))
            if bad.size:
                fail(bad[0], name, message.format(v=v[bad[0]]))

    _check_columns(frame, steady, fail)
    for name, value in spec.defaults:
        if name not in frame:
            frame[name] = value
    return frame


def _check_columns(frame, steady, fail):
    """Rules on a whole column or between columns."""
    if "rh_pct" in frame:
        rh = frame["rh_pct"].to_numpy()
        if rh.max() <= 1 and rh.max() > 0:
            fail(0, "rh_pct", "every relative humidity is within [0, 1]: looks like a "
                              "fraction, expected percent")
    if "tilt_deg" in frame:
        tilt = frame["tilt_deg"].to_numpy()
        if tilt.max() < math.pi / 2:
            fail(0, "tilt_deg", "every tilt is below π/2: looks like radians, expected degrees")
    if "force_max_N" in frame:
        high, low = frame["force_max_N"].to_numpy(), frame["force_min_N"].to_numpy()
        bad = np.flatnonzero(~steady & ~(high > low))
        if bad.size:
            i = bad[0]
            fail(i, "force_max_N", f"force_max_N {high[i]:g} N is not above force_min_N "
                                   f"{low[i]:g} N (the force at slip must exceed the force "
                                   "after it)")
    if "time_s" in frame:
        t = frame["time_s"].to_numpy()
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = bad[0] + 1
            fail(i, "time_s", f"time {t[i]:g} s does not increase (the row before has "
                              f"{t[i - 1]:g} s)")
    if "friction_force_N" in frame:
        mu = frame["friction_force_N"].to_numpy() / frame["normal_force_N"].to_numpy()
        bad = np.flatnonzero((mu <= 0) | (mu >= 2))
        if bad.size:
            fail(bad[0], "friction_force_N", f"friction_force_N / normal_force_N = "
                                             f"{mu[bad[0]]:g} is outside (0, 2)")
        frame["mu"] = mu


def _not_finite(body, j, i, required) -> str:
    """Why cell (i, j) is not a finite number, in words."""
    fields = next(csv.reader([body.split("\n")[i]], skipinitialspace=True))
    cell = fields[j].strip()
    if not cell:
        what = "empty cell"
    elif cell.lower().lstrip("+-") == "nan":
        what = f"'{cell}' (not a number)"
    else:
        what = f"'{cell}' is not finite"
    if required:
        return f"{what} in a required column"
    return f"{what}; fill every row of an optional column or remove it"
