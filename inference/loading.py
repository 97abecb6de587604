"""Measurement files as datasets: scene, checked values, defaults (DESIGN.md §3).

The reading and every rule a file can break live in :mod:`.reading` (one
reader for measurements, traces and designs); this module turns a read
:class:`~.reading.Table` into the :class:`Dataset` the scenes fit: defaults
of absent optional columns filled (``direction`` +1 for a column, −1 for
static Janssen; ``regime`` stick-slip), a slider's ``mu`` computed from its
forces, and a note of what an absent optional column made the fit assume.
"""

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .reading import (
    KINDS,
    LABEL_COLUMNS,
    LOADING_START_COLUMNS,
    SCENE_NAMES,
    TEXT_COLUMNS,
    SceneSpec,
    read_table,
)

__all__ = ["SceneSpec", "KINDS", "SCENE_NAMES", "LABEL_COLUMNS", "TEXT_COLUMNS", "Dataset",
           "load_dataset", "load_datasets", "dataset_from_table", "sniff_kind",
           "assumptions", "ASSUMED", "loading_start_source", "loading_start_columns",
           "loading_start_note"]


#: What the fit assumes when a kind's optional column is absent (DESIGN.md §3:
#: "the report says what was assumed"). Only columns the kind's model reads.
ASSUMED = {
    ("column", "velocity_um_s"): "one velocity (no b); mu_d_ref is the friction at the "
                                 "file's velocity",
    ("column", "rh_pct"): "one humidity (no c_rh)",
    ("column", "direction"): "direction +1 (piston pushed up) on every row",
    ("slider", "rh_pct"): "one humidity (no c_rh_slider)",
    ("stickslip", "height_mm"): "height 77 mm (the paper's 380 g column); a slider on a "
                                "spring instead: give normal_load_N and stiffness_N_m "
                                "(columns or --set)",
    ("stickslip", "rh_pct"): "one humidity (no c_rh_s, no c_rh_beta_s)",
    ("stickslip", "force_min_N"): "no F_min observed (every row steady): the F_min level "
                                  "rests on the steady rows and its prior",
    ("slider_stickslip", "rh_pct"): "one humidity",
    ("static_janssen", "direction"): "direction -1 (friction mobilised upwards) on every row",
    ("wall_stress", "velocity_um_s"): "one velocity (no b); mu_d_ref is the friction at the "
                                      "file's velocity",
    ("wall_stress", "rh_pct"): "one humidity (no c_rh)",
    ("wall_stress", "direction"): "direction +1 (piston pushed up) on every row",
}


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
        A key of :data:`KINDS` (``tripod`` or ``static_janssen`` for the
        static scene, else the scene's name).
    frame : pandas.DataFrame
        The data under canonical column names: numbers as float64, ``regime``
        and ``friction`` as lower-case strings, ``trial`` as given; defaults filled (``direction``
        +1 for a column, −1 for static Janssen; ``regime`` ``stick-slip``) and
        a slider's ``mu`` computed from ``friction_force_N / normal_force_N``
        when given that way. Empty cells allowed on steady rows are NaN.
    rows : numpy.ndarray
        The file's line number of each row of ``frame`` (for error messages).
    ignored : tuple of str
        Columns of the file that its kind does not use (not read).
    notes : tuple of str
        How the file was read when it was not plain CSV (decimal commas...).
    given : tuple of str
        The columns the file itself held (before defaults were filled).
    """

    path: Path
    scene: str
    kind: str
    frame: pd.DataFrame = field(repr=False)
    rows: np.ndarray = field(repr=False)
    ignored: tuple = ()
    notes: tuple = ()
    given: tuple = ()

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
        The CSV file (what it may look like: :mod:`.reading`).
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
    return dataset_from_table(read_table(path, expect=expect))


def loading_start_source(columns):
    """The columns a stick-slip file's cycles are read from: ``(start, slip)``, or None.

    ``start`` is the force each cycle's loading started from, the ``F_min`` of
    eqs. (2)–(3); ``slip`` the force at its slip. ``janssen events`` writes, per
    cycle, ``force_min_N`` *after that cycle's own slip* and ``force_start_N`` after
    the previous one (its loading's start), with the ends of the cycle's fitted
    loading line (``force_start_fit_N``, ``force_max_fit_N``): a table holding
    them is read as a fit of its record reads it (:func:`.events.trace_dataset`),
    the fitted line's ends where both are given (the extremes of noisy samples
    are biased outwards by about one noise sd; the line's ends are not), else
    ``force_start_N``. None: no such column, ``force_min_N`` is the start (the
    meaning DESIGN.md §2 gives it, and the one ``janssen simulate`` writes).
    """
    have = set(columns)
    if {"force_start_fit_N", "force_max_fit_N"} <= have:
        return "force_start_fit_N", "force_max_fit_N"
    if "force_start_N" in have:
        return "force_start_N", "force_max_N"
    if "force_start_fit_N" in have:
        return "force_start_fit_N", "force_max_N"
    return None


def loading_start_columns(frame, *, path=None, rows=None):
    """``frame`` with ``force_min_N`` and ``force_max_N`` the start and the slip of each
    cycle's loading (:func:`loading_start_source`), its start columns dropped.

    Raises
    ------
    InputError
        Where a stick-slip row's slip force is not above its start (no stick time),
        naming the file, row and column.
    """
    source = loading_start_source(frame.columns)
    if source is None:
        return frame
    start, slip = source
    out = frame.assign(force_min_N=frame[start], force_max_N=frame[slip]).drop(
        columns=[c for c in LOADING_START_COLUMNS if c in frame])
    rise = (out["force_max_N"] - out["force_min_N"]).to_numpy(float)
    bad = np.flatnonzero(rise <= 0)   # NaN (a steady row) compares False
    if bad.size:
        i = int(bad[0])
        row = None if rows is None else int(np.asarray(rows)[i])
        raise InputError(f"{slip} {out['force_max_N'].iloc[i]:g} N is not above {start} "
                         f"{out['force_min_N'].iloc[i]:g} N: the cycle has no stick time",
                         file=path, row=row, column=slip)
    return out


def loading_start_note(dataset):
    """Which force a stick-slip dataset's cycles load from, in words (its ``given``
    columns, :func:`loading_start_source`), or None where there is nothing to say.

    A slider table without a start column is ambiguous: its ``force_min_N`` may be
    the start (as DESIGN.md §2 and ``janssen simulate`` mean it) or the force after
    the row's own slip (as ``janssen events`` writes it); the note says which was
    taken. A column's ``F_min`` is a fitted level, the same in either reading.
    """
    source = loading_start_source(dataset.given)
    if source is not None:
        start, slip = source
        read = (f"each cycle's loading start and slip force from {start} and {slip} (the "
                "ends of its fitted loading line, as the fit of a record reads them)"
                if slip != "force_max_N" else f"each cycle's loading start from {start}")
        return (f"{read}: a cycle loads from the force after the previous slip, not from "
                "the one after its own")
    if dataset.kind == "slider_stickslip" and "force_min_N" in dataset.given:
        return ("force_min_N taken as the force each cycle's loading started from (no "
                "force_start_N column); if it is the force after the row's own slip, as in "
                "a janssen events table, keep that table's force_start_N column")
    return None


def dataset_from_table(table) -> Dataset:
    """The :class:`Dataset` of a measurement file read by :func:`.reading.read_table`
    (a stick-slip file's cycles loading from :func:`loading_start_columns`)."""
    spec, frame = table.spec, table.frame
    given = tuple(frame.columns)
    frame = loading_start_columns(frame, path=table.path, rows=table.rows)
    if "friction_force_N" in frame:
        frame["mu"] = frame["friction_force_N"].to_numpy() / frame["normal_force_N"].to_numpy()
    for name, value in spec.defaults:
        if name not in frame:
            frame[name] = value
    return Dataset(path=table.path, scene=spec.scene, kind=spec.kind, frame=frame,
                   rows=table.rows, ignored=table.ignored, notes=table.notes, given=given)


def sniff_kind(path) -> str:
    """The kind of a file (``column``, ``trace``...).

    Raises the same :class:`InputError` as :func:`load_dataset` for a bad file.
    """
    return read_table(path).spec.kind


def load_datasets(paths: Iterable, *, expect=None) -> list:
    """Read several files with :func:`load_dataset`; the first bad one raises."""
    return [load_dataset(p, expect=expect) for p in paths]


def assumptions(dataset) -> list:
    """What the fit of ``dataset`` assumes for its absent optional columns, in words."""
    notes = [f"no {column}: {text}" for (kind, column), text in ASSUMED.items()
             if kind == dataset.kind and column not in dataset.given]
    if (start := loading_start_note(dataset)) is not None:
        notes.append(start)
    if dataset.kind == "stickslip":
        # local: `janssen events` imports this module (for Dataset); the scene module
        # and the model builders it imports cost ~70 ms that it never needs
        from janssen.models.scene_stickslip import known_force_min

        known = known_force_min(dataset.frame)
        if known is not None:
            notes.append(f"one force_min_N ({known:g} N) on every stick-slip row: no scatter "
                         "to fit a noise from, so F_min is taken as known (no f_min, "
                         "f_min_slope or sigma_f_min)")
    return notes
