"""One reader for every CSV the toolkit takes: measurements, force traces, designs.

DESIGN.md §3. Everything a file may hold is in three tables of this module:

- :data:`KINDS`, the kinds of file (one :class:`SceneSpec` each: its
  required and optional columns, the defaults of the optional ones, the
  columns whose empty cells are missing samples); a new kind of experiment is
  one entry;
- :data:`CELL_RULES`, the rules every cell of a column obeys (sign, range), and
  :data:`PLAUSIBLE`, the magnitudes beyond which a value is a unit mistake (the
  message says what it would be in each other unit that makes it plausible), the
  same for a measurement, a trace and a design, whatever unit the header writes;
- :data:`ALIASES`, other spellings of a column that say the same thing
  (``rh_pct_dry``: percent, even when every value is at most 1 %).

:func:`read_table` reads a file into a :class:`Table` under these rules.
Every rule a file can break is one :class:`~.errors.InputError` line naming
the file, the row (the file's own line number: the header of a file without
leading comments is row 1) and the column.

What a file may look like:

- UTF-8 with or without a BOM, or Windows-1252/Latin-1 (a spreadsheet's
  "CSV" export, with ``µ`` in a header); CRLF or LF line ends; ``#`` comment
  lines and blank lines anywhere (row numbers still count them);
- comma-separated with decimal points, or, as a spreadsheet in a European
  locale writes it, ``;``-separated (or tab-separated) with decimal commas
  or decimal points. A file that mixes the two decimal marks, or a
  comma-separated file whose rows hold more fields than its header (decimal
  commas taken as separators), is refused with the conversion to make, never
  guessed;
- columns the toolkit does not know (sample ids, slip, time stamps, notes)
  are ignored and listed in :attr:`Table.ignored`; a name close to a known
  one (``force_n``, ``heigth_mm``, ``velocity_um_S``) is an error that says
  "did you mean". Names are case-sensitive, as units are (mN is not MN),
  except those without a unit (``Direction``, ``MU``);
- a unit other than the column's own, converted (:data:`UNIT_FACTORS`:
  ``force_mN``, ``height_cm``, ``velocity_nm_s``, ``time_ms``), and the unit in
  brackets as a spreadsheet header often has it (``Height (mm)``,
  ``Force [mN]``, ``Velocity (µm/s)``, ``RH (%)``), each conversion a note;
- empty unnamed trailing columns and lines of separators only (a
  spreadsheet's formatted but empty cells): dropped, with a note.

Speed: pandas' C parser reads the numbers from bytes, NumPy checks every
line's field count from the separator positions, and only a file that fails
is read again cell by cell to say where. A 10⁶-row, 4-column trace took
0.65–0.82 s (best of 5) on the shared two-core machine at load 5–7, of which
the pandas parse alone is 0.26–0.45 s; ``python -m janssen.inference.reading``
measures it.
"""

import csv
import dataclasses
import difflib
import io
import math
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError

__all__ = ["SceneSpec", "KINDS", "MEASUREMENT_KINDS", "SCENE_NAMES", "LABEL_COLUMNS",
           "TEXT_COLUMNS", "KNOWN_COLUMNS", "WRITTEN_COLUMNS", "LOADING_START_COLUMNS", "ALIASES",
           "CELL_RULES", "REGIMES", "PLAUSIBLE", "Plausible", "Table", "read_table", "check_cells",
           "plausibility_error", "parse_numbers"]

SCENE_NAMES = ("column", "slider", "stickslip", "slider_stickslip", "static", "wall_stress",
               "trace")
# A free label any file may carry (the tripod design numbers its trials, and
# ``janssen simulate`` copies a design's columns into its output); kept as text.
# ``run`` names the run a row belongs to (a day, a bead batch: ``--pool``).
LABEL_COLUMNS = ("trial", "run")
TEXT_COLUMNS = frozenset({"regime", "friction", *LABEL_COLUMNS})
REGIMES = ("stick-slip", "steady")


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
    missing_ok : tuple of str
        Columns whose empty or NaN cells are missing samples (kept as NaN),
        not errors: a force record's dropped samples.
    signed : tuple of str
        Columns exempt from the sign rules of :data:`CELL_RULES` (a force
        probe reads slightly negative around zero force).
    detect : str, optional
        A column whose presence alone decides this kind (``time_s`` for a
        trace, ``friction`` for static Janssen).
    """

    kind: str
    scene: str
    required: tuple
    optional: tuple = ()
    defaults: tuple = ()
    missing_ok: tuple = ()
    signed: tuple = ()
    detect: str | None = None

    @property
    def columns(self) -> tuple:
        """Every column a file of this kind may hold, required ones first."""
        seen = dict.fromkeys(c for alternative in self.required for c in alternative)
        return tuple(seen) + tuple(c for c in (*self.optional, *LABEL_COLUMNS) if c not in seen)

    @property
    def label(self) -> str:
        """The kind in words."""
        return {"static_janssen": "static Janssen"}.get(self.kind, self.kind)

    def describe(self) -> str:
        """What the header needs, in words (for error messages)."""
        sets = [", ".join(alternative) for alternative in self.required]
        text = " or ".join(f"({s})" for s in sets) if len(sets) > 1 else sets[0]
        return text + (" (friction = static)" if self.kind == "static_janssen" else "")


#: Columns of ``janssen events``' per-cycle table that say where each cycle's loading
#: started and ended (:data:`janssen.inference.events.EVENT_COLUMNS`): ``force_start_N``
#: the force after the *previous* slip, ``force_start_fit_N`` and ``force_max_fit_N``
#: the ends of the cycle's fitted loading line. A stick-slip file holding them is read
#: as its record is (:func:`janssen.inference.loading.loading_start_columns`): its
#: ``force_min_N`` (the force after the row's *own* slip) is not the loading's start.
LOADING_START_COLUMNS = ("force_start_N", "force_start_fit_N", "force_max_fit_N")

KINDS = {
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
        # force_min_N is needed on stick-slip rows only (_check_stick_rows_start): a
        # steady row has no slip to start from, so a file of steady rows (which says
        # so in its regime column) may have no force_min_N column.
        required=(("velocity_um_s", "force_max_N", "force_min_N"),
                  ("velocity_um_s", "force_max_N", "regime")),
        optional=("height_mm", "rh_pct", "t_stick_s", "regime", "force_max_sd_N", "cycle",
                  *LOADING_START_COLUMNS),
        defaults=(("regime", "stick-slip"),)),
    "tripod": SceneSpec(kind="tripod", scene="static", required=(("tilt_deg",),)),
    "static_janssen": SceneSpec(
        kind="static_janssen", scene="static", required=(("height_mm", "force_N", "friction"),),
        optional=("direction", "force_sd_N"), defaults=(("direction", -1.0),),
        detect="friction"),
    "trace": SceneSpec(
        kind="trace", scene="trace", required=(("time_s", "force_N"),),
        optional=("velocity_um_s", "rh_pct", "height_mm", "displacement_um", "stiffness_N_m",
                  "normal_load_N"),
        missing_ok=("time_s", "force_N", "velocity_um_s", "rh_pct", "height_mm",
                    "displacement_um"),
        signed=("force_N", "displacement_um"), detect="time_s"),
    # A single slider on a spring (not a column): its strength is F_N µs(t); the
    # spring's k and the normal load are the file's own (real records come from
    # different springs). After "trace": a record with normal_load_N stays a trace.
    "slider_stickslip": SceneSpec(
        kind="slider_stickslip", scene="slider_stickslip",
        required=(("velocity_um_s", "force_max_N", "force_min_N", "stiffness_N_m",
                   "normal_load_N"),),
        optional=("rh_pct", "t_stick_s", "regime", "force_max_sd_N", "cycle",
                  *LOADING_START_COLUMNS),
        defaults=(("regime", "stick-slip"),), detect="normal_load_N"),
    # A wall normal-stress sensor in a moving column (DESIGN.md §7): σ_rr = K σ_zz at
    # the sensor, the measurement that reads K apart from K·µ.
    "wall_stress": SceneSpec(
        kind="wall_stress", scene="wall_stress",
        required=(("height_mm", "sensor_height_mm", "wall_stress_Pa"),),
        optional=("velocity_um_s", "direction", "rh_pct", "wall_stress_sd_Pa"),
        defaults=(("direction", 1.0),), detect="wall_stress_Pa"),
}
"""File kinds by name; :attr:`SceneSpec.scene` maps each kind to its scene."""

#: Kinds a measurement file may be (all of :data:`KINDS`).
MEASUREMENT_KINDS = tuple(KINDS)

#: Every column name any kind knows, and the design-only ones (``janssen simulate``).
KNOWN_COLUMNS = frozenset(c for spec in KINDS.values() for c in spec.columns)

#: Columns the toolkit writes that no kind reads: those of ``janssen events``'
#: per-cycle table (:data:`janssen.inference.events.EVENT_COLUMNS`) beyond the
#: stick-slip columns (and :data:`LOADING_START_COLUMNS`, which those kinds read). A
#: fit ignores them, as any column it does not know, but does not take them for a
#: misspelt known name (``amplitude_N``): what the toolkit writes, it reads back.
WRITTEN_COLUMNS = frozenset({"t_slip_s", "loading_slope_N_s", "amplitude_N"})

#: Units a header may give instead of a column's own, by the column's unit:
#: ``{own unit: {other unit: factor to the own unit}}``. ``force_mN`` is read
#: as ``force_N`` × 1e-3, ``height_cm`` as ``height_mm`` × 10. Unit symbols are
#: case-sensitive (mN is not MN); ``u`` stands for µ.
UNIT_FACTORS = {
    "mm": {"nm": 1e-6, "um": 1e-3, "cm": 10.0, "m": 1e3},
    "um": {"nm": 1e-3, "mm": 1e3, "m": 1e6},
    "N": {"uN": 1e-6, "mN": 1e-3, "kN": 1e3},
    "um_s": {"nm_s": 1e-3, "mm_s": 1e3, "m_s": 1e6},
    "s": {"ms": 1e-3, "us": 1e-6, "min": 60.0, "h": 3600.0},
    "N_m": {"N_mm": 1e3, "mN_mm": 1.0, "kN_m": 1e3},
    "Pa": {"kPa": 1e3, "MPa": 1e6},
}
# A header that writes its unit in brackets: "Height (mm)", "force [mN]", "RH (%)".
_BRACKETED = re.compile(r"^\s*([^\(\[]*?)\s*[\(\[]\s*([^\)\]]+?)\s*[\)\]]\s*$")
_UNIT_WORDS = {"%": "pct", "°": "deg", "/": "_", " ": "", "·": "", ".": ""}

# Known columns without a unit in their name.
_UNITLESS = frozenset(c for c in KNOWN_COLUMNS if "_" not in c)

#: Other header spellings → (canonical name, what the spelling asserts).
#: ``rh_pct_dry``: the values are percent even if all are ≤ 1 % (a dry run),
#: which the fraction check would otherwise refuse.
ALIASES = {"rh_pct_dry": ("rh_pct", "percent")}

# Empty cells allowed on the steady rows of a stickslip file (simulate writes
# these rows with an empty force_max_N and force_min_N, DESIGN.md §6: no slip, so
# neither a force at the slip nor one after it).
_EMPTY_WHEN_STEADY = frozenset({"force_max_N", "force_min_N", "t_stick_s", "force_max_sd_N",
                                *LOADING_START_COLUMNS})

_NAN_WORDS = ("nan", "NaN", "NAN")
_SKIP_LINE = re.compile(r"^[^\S\n]*(?:#|$)", re.M)   # blank or comment line
_SKIP_LINE_BYTES = re.compile(_SKIP_LINE.pattern.encode(), re.M)   # the same, in ASCII bytes
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:inf|infinity|nan)",
                     re.IGNORECASE)
# First bytes of a line that may be blank or a comment.
_MAYBE_SKIPPED = np.frombuffer(b"#\n \t", dtype=np.uint8)
_COMMA_NUMBER = re.compile(r"[+-]?\d*,\d+(?:[eE][+-]?\d+)?")
# A decimal comma between digits, as a row of a comma-separated file shows it
# when a European spreadsheet wrote its numbers.
_DIGIT_COMMA_DIGIT = re.compile(r"\d,\d")
#: How many data lines the dialect sniffer looks at (a whole 10⁶-row trace is
#: not scanned twice; a later decimal comma is still caught cell by cell).
SNIFF_LINES = 200
#: Closeness (difflib ratio) above which an unknown column name is taken for
#: a misspelt known one: catches ``heigth_mm`` (0.89), ``force`` (0.83),
#: ``velocity`` (0.76); leaves ``slip_mm``, ``sample_id``, ``timestamp``.
NEAR_MISS_RATIO = 0.75


# ------------------------------------------------------------------ cell rules

def _force_rules(what="force"):
    return [(lambda v: v <= 0, what + " {v:g} N is not positive")]


_POSITIVE_SD = [(lambda v: v <= 0, "standard deviation {v:g} N is not positive")]

#: Per-cell rules of each column, applied to finite values in this order:
#: ``(bad(values) -> bool array, message)``: sign and range, physics not units
#: (the plausible magnitudes, which catch a unit mistake, are :data:`PLAUSIBLE`).
CELL_RULES = {
    "height_mm": [(lambda v: v <= 0, "height {v:g} mm is not positive")],
    "force_N": _force_rules(),
    "force_max_N": _force_rules(),
    "force_min_N": _force_rules(),
    **{name: _force_rules() for name in LOADING_START_COLUMNS},
    "friction_force_N": _force_rules(),
    "normal_force_N": _force_rules(),
    "force_sd_N": _POSITIVE_SD,
    "force_max_sd_N": _POSITIVE_SD,
    "velocity_um_s": [(lambda v: v <= 0, "velocity {v:g} µm/s is not positive")],
    "rh_pct": [(lambda v: (v < 0) | (v > 100),
                "relative humidity {v:g} % is outside [0, 100]")],
    "direction": [(lambda v: (v != 1) & (v != -1), "direction {v:g} is not +1 or -1")],
    "tilt_deg": [(lambda v: (v <= 0) | (v >= 90), "tilt {v:g}° is outside (0, 90) degrees")],
    "mu": [(lambda v: (v <= 0) | (v >= 2), "friction coefficient {v:g} is outside (0, 2)")],
    "t_stick_s": [(lambda v: v <= 0, "stick time {v:g} s is not positive")],
    # a record's cycles in time order (janssen events numbers them): rows numbered
    # n and n + 1 are consecutive cycles, whose F_max the slider model links (AR(1))
    "cycle": [(lambda v: (v < 0) | (v != np.floor(v)), "cycle {v:g} is not a whole number "
                                                        "0, 1, 2, …")],
    "stiffness_N_m": [
        (lambda v: v <= 0, "spring stiffness {v:g} N/m is not positive"),
        (lambda v: v > 1e9, "spring stiffness {v:g} N/m is implausibly large (over 1 GN/m)")],
    "normal_load_N": _force_rules("normal load"),
    "sensor_height_mm": [(lambda v: v < 0, "sensor height {v:g} mm is below the piston "
                                           "(negative)")],
    "wall_stress_Pa": [(lambda v: v <= 0, "wall stress {v:g} Pa is not positive")],
    "wall_stress_sd_Pa": [(lambda v: v <= 0, "standard deviation {v:g} Pa is not positive")],
}


@dataclass(frozen=True)
class Plausible:
    """The magnitudes a quantity can take, in its column's own unit.

    A value outside them is a unit mistake rather than physics, and the message
    says what the value would be in each other unit of the column's family
    (:data:`UNIT_FACTORS`) that puts it inside, naming all of them when several do
    (it does not guess which was meant). The range is the same whatever unit the
    header writes: ``height_m`` 9 is a 9 m column, ``height_mm`` 9000 too.

    Attributes
    ----------
    quantity : str
        The quantity in words, for the message.
    low, high : float
        The range, in the column's own unit (``low`` 0: no lower bound).
    small, large : str
        Why a value below ``low`` or above ``high`` is not one.
    """

    quantity: str
    low: float
    high: float
    small: str = ""
    large: str = ""


_FORCE = Plausible("force", 0.0, 1e4, large="implausibly large (over 10 kN, beyond the "
                                              "force probes of these experiments)")

#: Plausible magnitudes of each column (:class:`Plausible`). Heights: from one bead
#: diameter (1.58 mm in the paper; 1 mm) to 50 m, a tall silo (industrial silos stand
#: a few tens of metres; Janssen's law was made for them): the physics holds there
#: (x = 2KµH/R ~ 10³ in an 18 mm tube, log exprel stays exact to 10⁴), and 77000 in
#: height_mm (77 mm in µm) is still caught. Velocities: 0.1 nm/s (slower than any
#: drive of these experiments, 5 nm/s) to 10 cm/s (inertial flow, not the
#: quasi-static friction these models describe). Forces: up to 10 kN, beyond the
#: force probes of the column, the slider and the tripod (the paper's are ~1–20 N),
#: so that millinewtons written as newtons are caught down to 10 N.
_HEIGHT = Plausible("height", 1.0, 5e4,
                    small="implausibly small (under 1 mm, less than a bead: not a column)",
                    large="implausibly large (over 50 m, taller than a silo)")
#: Wall normal stresses: 1 Pa to 1 MPa. The paper's 77 mm column pushed up presses its
#: wall with K·σ_zz ≈ 0.3 kPa (a sensor 7 mm below the free surface) to 7.7 kPa (at the
#: piston; ρ g = 47.8 kPa/m, exprel(2pH/R) ≈ 1.9); 1 Pa is ρ g h of a 0.02 mm layer,
#: far less than a bead, and 1 MPa ρ g h of a 20 m column: a kPa reading written as Pa
#: (or a MPa one as kPa) is caught.
_WALL_STRESS = Plausible("wall stress", 1.0, 1e6,
                         small="implausibly small (under 1 Pa, the weight of a layer of "
                               "beads 0.02 mm deep)",
                         large="implausibly large (over 1 MPa, the weight of a 20 m column "
                               "of beads)")
PLAUSIBLE = {
    "height_mm": _HEIGHT,
    "velocity_um_s": Plausible("velocity", 1e-4, 1e5,
                               small="implausibly slow (below 0.1 nm/s)",
                               large="implausibly fast (over 10 cm/s)"),
    **dict.fromkeys(("force_N", "force_max_N", "force_min_N", *LOADING_START_COLUMNS,
                     "friction_force_N", "normal_force_N", "force_sd_N", "force_max_sd_N"),
                    _FORCE),
    "normal_load_N": dataclasses.replace(_FORCE, quantity="normal load"),
    # The sensor's height: at most the column's (its own rule, _check_columns), so only
    # the column's 50 m bound; 0 (at the piston) is allowed.
    "sensor_height_mm": dataclasses.replace(_HEIGHT, quantity="sensor height", low=0.0),
    "wall_stress_Pa": _WALL_STRESS,
    "wall_stress_sd_Pa": dataclasses.replace(_WALL_STRESS, low=0.0),
}

#: The units of each family: ``(symbol, factor to the family's own unit, name in
#: words, shown)``; a value is shown in the first unit marked ``shown`` in which it is
#: at least 1 (``77 mm``, ``9 m``, not ``7.7 cm``).
_UNITS = {
    "mm": (("m", 1e3, "metres", True), ("cm", 10.0, "centimetres", False),
           ("mm", 1.0, "millimetres", True), ("µm", 1e-3, "micrometres", True),
           ("nm", 1e-6, "nanometres", True)),
    "N": (("kN", 1e3, "kilonewtons", True), ("N", 1.0, "newtons", True),
          ("mN", 1e-3, "millinewtons", True), ("µN", 1e-6, "micronewtons", True)),
    "um_s": (("m/s", 1e6, "metres per second", True), ("mm/s", 1e3, "mm/s", True),
             ("µm/s", 1.0, "µm/s", True), ("nm/s", 1e-3, "nm/s", True)),
    "Pa": (("MPa", 1e6, "megapascals", True), ("kPa", 1e3, "kilopascals", True),
           ("Pa", 1.0, "pascals", True)),
}


def _own_unit(name):
    """The family (:data:`UNIT_FACTORS` key) of a canonical column name."""
    return next(u for u in sorted(UNIT_FACTORS, key=len, reverse=True)
                if name.endswith("_" + u))


def _header_unit(unit):
    """A unit's spelling in a header (``µm`` → ``um``, ``m/s`` → ``m_s``)."""
    return unit.replace("µ", "u").replace("/", "_")


def _shown(value, own):
    """``value`` [own unit] in the first shown unit of :data:`_UNITS` where it is ≥ 1."""
    units = [u for u in _UNITS[own] if u[3]]
    symbol, factor, _, _ = next((u for u in units if abs(value) >= u[1]), units[-1])
    return f"{value / factor:.4g} {symbol}"


def plausibility_error(name, value, *, unit=None):
    """Why ``value`` of column ``name`` is implausible, or None if it is plausible.

    Parameters
    ----------
    name : str
        Canonical column name (a key of :data:`PLAUSIBLE`).
    value : float
        The value in the column's own unit (after any conversion of the header's).
    unit : str, optional
        The unit the header wrote (:data:`UNIT_FACTORS` spelling, ``m`` for
        ``height_m``); default the column's own.

    Returns
    -------
    str or None
        One line: the value as written, the bound it breaks, and what it would be in
        each other unit that makes it plausible.
    """
    rule, own = PLAUSIBLE[name], _own_unit(name)
    magnitude = abs(value)
    if rule.low <= magnitude <= rule.high:
        return None
    units = {_header_unit(symbol): (symbol, factor, words)
             for symbol, factor, words, _ in _UNITS[own]}
    symbol, factor, _ = units[own if unit is None else unit]
    as_written = value / factor
    stem = name[: -len(own)]
    options = [f"{words} ({_shown(as_written * other_factor, own)} as {stem}{other})"
               for other, (other_symbol, other_factor, words) in units.items()
               if other_symbol != symbol
               and rule.low <= abs(as_written) * other_factor <= rule.high]
    why = rule.small if magnitude < rule.low else rule.large
    guess = ("looks like " + " or ".join(options)) if options else \
        f"not a plausible {rule.quantity} in any of " + ", ".join(
            s for s, _, _, _ in _UNITS[own])
    return f"{rule.quantity} {as_written:g} {symbol} is {why}: {guess}"


#: Columns that describe the set-up of a whole file: one value per file.
PER_FILE_COLUMNS = ("stiffness_N_m", "normal_load_N")


def check_cells(path, name, values, rows, *, signed=False, unit=None):
    """Apply :data:`CELL_RULES` and :data:`PLAUSIBLE` of column ``name`` to its finite
    ``values``.

    Parameters
    ----------
    path : Path
        The file, for the message.
    name : str
        Canonical column name.
    values : numpy.ndarray
        Float values (NaN cells are skipped: whether they are allowed is the
        caller's rule).
    rows : numpy.ndarray
        The file's line number of each value.
    signed : bool
        Skip the sign rules (a trace's force may read below zero; its magnitude
        is still checked).
    unit : str, optional
        The unit the header wrote the column in (``m`` for ``height_m``,
        :data:`UNIT_FACTORS`), for the plausibility message; ``values`` are in the
        column's own unit.

    Raises
    ------
    InputError
        At the first cell that breaks a rule.
    """
    for rule, message in CELL_RULES.get(name, ()):
        if signed and "not positive" in message:
            continue
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(rule(values) & np.isfinite(values))
        if bad.size:
            i = bad[0]
            raise InputError(message.format(v=values[i]), file=path, row=int(rows[i]),
                             column=name)
    if name in PLAUSIBLE:
        rule = PLAUSIBLE[name]
        with np.errstate(invalid="ignore"):
            magnitude = np.abs(values)
            bad = np.flatnonzero(((magnitude < rule.low) | (magnitude > rule.high))
                                 & np.isfinite(values))
        if bad.size:
            i = bad[0]
            own = _own_unit(name)
            column = name if unit in (None, own) else name[: -len(own)] + unit
            raise InputError(plausibility_error(name, float(values[i]), unit=unit),
                             file=path, row=int(rows[i]), column=column)


# --------------------------------------------------------------------- the table

@dataclass(frozen=True, eq=False)
class Table:
    """A file read under the rules of its kind.

    Attributes
    ----------
    path : Path
    spec : SceneSpec or None
        The kind (None for a design, whose columns are the caller's).
    frame : pandas.DataFrame
        The known columns under canonical names: numbers as float64 (NaN
        where a cell is allowed empty), text columns as stripped strings.
        For a design (``kind="design"``) every column, as the file's text
        (numbers with a decimal point).
    rows : numpy.ndarray
        The file's line number of each row of ``frame``.
    ignored : tuple of str
        Columns the file holds that its kind does not use (as the header
        spells them).
    notes : tuple of str
        How the file was read when it was not plain CSV ("';'-separated with
        decimal commas", "Windows-1252").
    percent : frozenset of str
        Columns whose header asserts percent (:data:`ALIASES`).
    units : dict
        ``{canonical name: unit}`` of the columns the header gave in another unit
        (``{"height_mm": "m"}`` for ``height_m``), converted to the own unit in
        ``frame``; :func:`check_cells` names the value as written.
    """

    path: Path
    spec: SceneSpec | None
    frame: pd.DataFrame
    rows: np.ndarray
    ignored: tuple = ()
    notes: tuple = ()
    percent: frozenset = frozenset()
    units: dict = dataclasses.field(default_factory=dict)


@dataclass(frozen=True)
class _Dialect:
    sep: str = ","
    decimal: str = "."

    def describe(self) -> str:
        seps = {";": "';'-separated", "\t": "tab-separated", ",": "comma-separated"}
        mark = "decimal commas" if self.decimal == "," else "decimal points"
        return f"{seps[self.sep]} with {mark}"


def read_table(path, kind=None, *, expect=None) -> Table:
    """Read one CSV file under the rules of its kind.

    Parameters
    ----------
    path : str or Path
    kind : str, optional
        A key of :data:`KINDS` to read the file as; ``"design"`` for a
        design of ``janssen simulate`` (all columns kept as text, the
        caller checks them with :func:`parse_numbers`); by default the kind
        is detected from the header (DESIGN.md §3).
    expect : str or iterable of str, optional
        Scene or kind names the caller accepts; a file of another kind is an
        error.

    Returns
    -------
    Table

    Raises
    ------
    InputError
        For any rule the file breaks, with the file, row and column.
    """
    path = Path(path)
    text, notes = _read_text(path)
    header_row, header_line, body, rows = _split(path, text)
    dialect = _sniff(path, header_line, body, header_row)
    if dialect != _Dialect():
        notes.append(f"read as {dialect.describe()}")
    fields, body, rows = _drop_empty_trailing_columns(
        path, _parse_header(path, header_line, header_row, dialect), body, rows, dialect,
        header_row, notes)
    names, percent, factors = _canonical_names(path, fields, header_row)
    units = {name: unit for name, (_, _, unit) in factors.items()}
    if kind == "design":
        frame = _parse_body(path, names, body, rows, dialect, text_only=True)
        for name, (field, factor, _) in factors.items():
            frame[name] = _converted_text(path, field, frame[name], rows, factor)
            notes.append(f"{field} read as {name} (x {factor:g})")
        return Table(path=path, spec=None, frame=frame, rows=rows, notes=tuple(notes),
                     percent=percent, units=units)
    known = [n for n in names if n in KNOWN_COLUMNS]
    spec = KINDS[kind] if kind is not None else _detect(path, known, header_row)
    _check_required(path, spec, known, header_row)
    if expect is not None:
        wanted = {expect} if isinstance(expect, str) else set(expect)
        if not wanted & {spec.scene, spec.kind}:
            raise InputError(f"this is a {spec.label} file; expected "
                             f"{' or '.join(sorted(wanted))}", file=path)
    used = [n for n in names if n in spec.columns]
    ignored = tuple(f for f, n in zip(fields, names, strict=True) if n not in spec.columns)
    frame = _parse_body(path, names, body, rows, dialect, keep=used)
    for name, (field, factor, _) in factors.items():
        if name in frame:
            frame[name] = frame[name] * factor
            notes.append(f"{field} read as {name} (x {factor:g})")
    frame = _check(path, spec, frame, rows, body, dialect, percent, names, units)
    if spec.kind == "stickslip":
        _check_stick_rows_start(path, frame, header_row)
    return Table(path=path, spec=spec, frame=frame, rows=rows, ignored=ignored,
                 notes=tuple(notes), percent=percent, units=units)


# --------------------------------------------------------------------- reading

def _read_text(path: Path):
    """The file's text with LF line ends, and notes on how it was decoded.

    The text is a str, or for a file of ASCII bytes with LF line ends (every
    file of numbers, a force record of 10⁶ rows among them) the bytes
    themselves: they are UTF-8 already, and decoding 40 MB only to encode it
    again for the parser cost ~0.15 s; :func:`_split` takes both.
    """
    if not path.exists():
        raise InputError("file not found", file=path)
    if path.is_dir():
        raise InputError("is a directory, expected a CSV file", file=path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot be read ({err.strerror or err})", file=path) from None
    if not data or data.isspace():
        raise InputError("the file is empty", file=path)
    if b"\x00" in data:
        row = data[: data.index(b"\x00")].count(b"\n") + 1
        raise InputError("holds NUL bytes: not a CSV text file (a spreadsheet or "
                         "UTF-16 file? export it as CSV UTF-8)", file=path, row=row)
    notes = []
    ascii_data = data[3:] if data.startswith(b"\xef\xbb\xbf") else data
    if ascii_data.isascii() and b"\r" not in ascii_data:
        return ascii_data, notes
    try:
        # (the utf-8-sig codec is several times slower than utf-8 on a large file)
        text = data[3:].decode("utf-8") if data.startswith(b"\xef\xbb\xbf") \
            else data.decode("utf-8")
    except UnicodeDecodeError as err:
        # A spreadsheet's plain "CSV" export in Western Europe is Windows-1252
        # (µ is byte 0xB5). Numbers are ASCII in every such encoding, so only
        # header and label text depend on the choice.
        try:
            text = data.decode("cp1252")
        except UnicodeDecodeError:
            row = data[: err.start].count(b"\n") + 1
            raise InputError(f"is not UTF-8 or Windows-1252 text (byte "
                             f"0x{data[err.start]:02x}); save it as CSV UTF-8", file=path,
                             row=row) from None
        notes.append("decoded as Windows-1252 (not UTF-8)")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text, notes


class _Body:
    """The data lines: text, UTF-8 bytes (ending in a newline) and the byte
    position of each line end, computed once for every check that needs them.

    Made from the text, or from the UTF-8 bytes (``raw``), whose text is then
    decoded only if a check asks for it (a plain comma-separated file's never is).
    """

    def __init__(self, text: str | None = None, *, raw: bytes | None = None):
        self._text = text
        self.raw = text.encode("utf-8") if raw is None else raw
        self.bytes = np.frombuffer(self.raw, dtype=np.uint8)
        # the last line ends at the end of the data (no newline is stored)
        self.ends = np.append(np.flatnonzero(self.bytes == ord("\n")), self.bytes.size)

    @property
    def text(self) -> str:
        if self._text is None:
            self._text = self.raw.decode("utf-8")
        return self._text

    def line(self, i) -> str:
        start = 0 if i == 0 else int(self.ends[i - 1]) + 1
        return self.raw[start:int(self.ends[i])].decode("utf-8")

    def may_skip(self) -> bool:
        """Whether a line may be blank or a comment, from its first byte (the
        regex over a 10⁶-row body costs ~0.4 s, this a few ms)."""
        first = self.bytes[np.concatenate(([0], self.ends[:-1] + 1))]
        return bool(np.isin(first, _MAYBE_SKIPPED).any())


def _split(path, text):
    """Header line number and text; the data lines (comments dropped) and their
    line numbers in the file. ``text``: a str, or ASCII bytes (:func:`_read_text`)."""
    is_bytes = isinstance(text, bytes)
    newline, skip = (b"\n", _SKIP_LINE_BYTES) if is_bytes else ("\n", _SKIP_LINE)
    start, row = 0, 1
    while True:
        end = text.find(newline, start)
        line = text[start:] if end < 0 else text[start:end]
        if not skip.match(line):
            break
        if end < 0:
            raise InputError("the file is empty (no header, only comments or blank lines)",
                             file=path)
        start, row = end + 1, row + 1
    if is_bytes:
        line = line.decode("ascii")
    # The data lines without the trailing white space (what str.rstrip strips),
    # sliced once: a 10⁶-row body is 40 MB, and each copy of it costs.
    stop = len(text)
    while end >= 0 and stop > end + 1 and chr(text[stop - 1] if is_bytes
                                                else ord(text[stop - 1])).isspace():
        stop -= 1
    data = text[end + 1:stop] if end >= 0 else text[:0]
    body = _Body(raw=data) if is_bytes else _Body(data)
    if not body.raw:
        raise InputError("has a header but no data rows", file=path, row=row)
    if body.may_skip() and _SKIP_LINE.search(body.text):
        kept = [(i, s) for i, s in enumerate(body.text.split("\n")) if not _SKIP_LINE.match(s)]
        rows = row + 1 + np.array([i for i, _ in kept], dtype=np.int64)
        body = _Body("\n".join(s for _, s in kept))
        if not body.raw:
            raise InputError("has a header but no data rows", file=path, row=row)
    else:
        rows = np.arange(row + 1, row + 1 + body.ends.size, dtype=np.int64)
    return row, line, body, rows


def _sniff(path, header, body, row) -> _Dialect:
    """Separator and decimal mark, from the header and the first data lines."""
    if "," in header and not any(s in header for s in ";\t"):
        return _Dialect()
    seps = [s for s in ";\t" if s in header]
    if "," in header or len(seps) > 1:
        raise InputError("cannot tell the separator: the header holds "
                         f"{' and '.join(repr(s) for s in [',', *seps] if s in header)}; "
                         "separate columns with ',' (or ';' throughout)", file=path, row=row)
    if not seps:
        if "|" in header:
            raise InputError("wrong delimiter '|' in the header: separate columns with ','",
                             file=path, row=row)
        if " " in header.strip():
            raise InputError("wrong delimiter ' ' (spaces) in the header: separate columns "
                             "with ','", file=path, row=row)
        return _Dialect()  # one column: nothing to separate
    sep = seps[0]
    head = body.text[:int(body.ends[min(SNIFF_LINES, body.ends.size) - 1])].split("\n")
    cells = [c.strip().strip('"') for line in head for c in line.split(sep)]
    commas = any(_COMMA_NUMBER.fullmatch(c) for c in cells)
    return _Dialect(sep=sep, decimal="," if commas else ".")


def _parse_header(path, line, row, dialect) -> list:
    try:
        fields = next(csv.reader([line], delimiter=dialect.sep, strict=True,
                                 skipinitialspace=True))
    except csv.Error as err:
        raise InputError(f"the header is not valid CSV ({err})", file=path, row=row) from None
    fields = [f.strip().lstrip("\ufeff").strip() for f in fields]
    for i, f in enumerate(fields[: _named_fields(fields)]):
        if not f:
            raise InputError(f"header field {i + 1} is empty (a stray separator?)", file=path,
                             row=row)
    return fields


def _named_fields(fields) -> int:
    """How many fields precede the header's trailing empty ones."""
    n = len(fields)
    while n and not fields[n - 1]:
        n -= 1
    return n


def _drop_empty_trailing_columns(path, fields, body, rows, dialect, row, notes):
    """A spreadsheet export's empty trailing columns and separator-only lines, dropped.

    A spreadsheet writes ``a,b,,`` on every line when cells beyond the data
    were ever formatted, and lines of separators alone below the data. Both
    carry nothing: unnamed trailing columns whose every cell is empty are
    dropped, and so are lines that hold only separators (each with a note).
    An unnamed column that holds a value stays an error.

    Returns
    -------
    fields : list of str
        The header without its empty trailing fields.
    body : _Body
        The data lines without those fields and lines.
    rows : numpy.ndarray
        The file's line number of each kept line.
    """
    sep = dialect.sep
    extra = len(fields) - _named_fields(fields)
    # (on the bytes: a plain file's text is never decoded, see _Body)
    if not extra and f"{sep}\n".encode() not in body.raw and \
            not body.raw.endswith(sep.encode()):
        return fields, body, rows
    lines = body.text.split("\n")
    only_separators = re.compile(rf"^[{re.escape(sep)}\s]*$")
    keep = [i for i, line in enumerate(lines) if not only_separators.match(line)]
    if not extra and len(keep) == len(lines):
        return fields, body, rows
    tail = re.compile(rf"(?:\s*{re.escape(sep)}\s*){{{extra}}}$") if extra else None
    kept_lines = []
    for i in keep:
        line = lines[i]
        if tail is not None:
            cut = tail.search(line)
            if cut is None or line.count(sep) != len(fields) - 1:
                raise InputError(f"header field {_named_fields(fields) + 1} is empty but "
                                 "this row has a value under it: name the column",
                                 file=path, row=int(rows[i]))
            line = line[: cut.start()]
        kept_lines.append(line)
    if not kept_lines:
        raise InputError("has a header but no data rows", file=path, row=row)
    if extra:
        notes.append(f"{extra} empty unnamed column{'s' * (extra > 1)} dropped")
    if len(keep) < len(lines):
        dropped = len(lines) - len(keep)
        notes.append(f"{dropped} line{'s' * (dropped > 1)} of separators only skipped")
    return fields[: _named_fields(fields)], _Body("\n".join(kept_lines)), rows[keep]


def _normal(name: str) -> str:
    # µ (U+00B5) and μ (U+03BC) are the "u" of um_s; a header written with
    # either says the same unit.
    return name.replace("\u00b5", "u").replace("\u03bc", "u")


def _unbracketed(name: str) -> str:
    """``name_unit`` of a header that writes its unit in brackets.

    ``"Height (mm)"`` → ``height_mm``, ``"Velocity [µm/s]"`` → ``velocity_um_s``,
    ``"RH (%)"`` → ``rh_pct``: the quantity in lower case with ``_`` for spaces,
    the unit as written (its case is its meaning) with ``/`` → ``_`` and
    ``%`` → ``pct``. Any other name is returned unchanged.
    """
    match = _BRACKETED.match(name)
    if not match or not match.group(1):
        return name
    quantity = re.sub(r"[\s\-]+", "_", match.group(1).strip().lower())
    unit = match.group(2)
    for symbol, word in _UNIT_WORDS.items():
        unit = unit.replace(symbol, word)
    return f"{quantity}_{unit}"


def _unit_factor(name: str):
    """``(canonical name, factor, unit)`` of a known column written in another unit,
    else None.

    ``force_max_mN`` → ``("force_max_N", 1e-3, "mN")`` (:data:`UNIT_FACTORS`).
    """
    for own, others in UNIT_FACTORS.items():
        for unit, factor in others.items():
            if name.endswith("_" + unit):
                canonical = f"{name[: -len(unit)]}{own}"
                if canonical in KNOWN_COLUMNS:
                    return canonical, factor, unit
    return None


def _canonical_names(path, fields, row):
    """Canonical name of each header field (unknown ones as spelt), percent
    columns, and ``{canonical name: (field, factor, unit)}`` of each column given in
    another unit (the same for every kind of file, a design's too).

    A near miss of a known name is an error; a duplicated column too.
    """
    known_lower = {}
    for c in (*KNOWN_COLUMNS, *ALIASES):
        known_lower.setdefault(c.lower(), c)
    names, percent, factors = [], set(), {}
    for i, field in enumerate(fields):
        name = _normal(field)
        if name not in KNOWN_COLUMNS and name not in ALIASES:
            name = _unbracketed(name)
        if name.lower() in _UNITLESS:
            # no unit in the name, so its case means nothing ("Direction", "MU")
            name = name.lower()
        converted = None if name in KNOWN_COLUMNS else _unit_factor(name)
        if converted is not None:
            name, factors[converted[0]] = converted[0], (field, *converted[1:])
        if name in ALIASES:
            name, what = ALIASES[name]
            if what == "percent":
                percent.add(name)
        elif name not in KNOWN_COLUMNS and name not in WRITTEN_COLUMNS:
            guess = known_lower.get(name.lower()) or next(
                iter(difflib.get_close_matches(name, sorted(KNOWN_COLUMNS), n=1,
                                               cutoff=NEAR_MISS_RATIO)), None)
            if guess is not None:
                raise InputError(f"unknown column; did you mean '{guess}'? (names are "
                                 "case-sensitive, units in them too)", file=path, row=row,
                                 column=field)
        if name in names:
            raise InputError(f"duplicated column (fields {names.index(name) + 1} and {i + 1})",
                             file=path, row=row, column=name)
        names.append(name)
    return names, frozenset(percent), factors


def _detect(path, names, row) -> SceneSpec:
    """The kind whose required columns the (known) header names hold (DESIGN.md §3)."""
    have = set(names)
    decided = [k for k, s in KINDS.items() if s.detect in have]
    candidates = decided[:1] or [k for k, s in KINDS.items() if s.detect is None]
    fits = [k for k in candidates if any(have.issuperset(a) for a in KINDS[k].required)]
    needs = "; ".join(f"a {s.label} file needs {s.describe()}" for s in KINDS.values())
    if len(fits) > 1:
        raise InputError(f"the header fits several scenes ({', '.join(fits)}); drop the "
                         f"columns of all but one: {needs}", file=path, row=row)
    if fits:
        return KINDS[fits[0]]
    # the nearest alternative: fewest columns it does not use, then most required
    # columns present, then fewest missing
    scored = sorted((-len(have - set(KINDS[k].columns)), len(have & set(a)),
                     -len(set(a) - have), k, a)
                    for k in candidates for a in KINDS[k].required if have & set(a))
    # one entry per kind, its best alternative (two alternatives of one kind are no tie)
    scored = [entry for i, entry in enumerate(scored)
              if all(later[3] != entry[3] for later in scored[i + 1:])]
    if scored and (len(scored) < 2 or scored[-2][:3] < scored[-1][:3]):
        _check_required(path, KINDS[scored[-1][3]], names, row)
    raise InputError(f"cannot tell the scene from the columns "
                     f"({', '.join(names) or 'none known'}): {needs}", file=path, row=row)


def _check_required(path, spec, names, row):
    have = set(names)
    if any(have.issuperset(a) for a in spec.required):
        if spec.kind == "slider" and "mu" in have and \
                have & {"friction_force_N", "normal_force_N"}:
            raise InputError("give either mu or friction_force_N with normal_force_N, "
                             "not both", file=path, row=row, column="mu")
        return
    best = max(spec.required, key=lambda a: len(have & set(a)))
    missing = [c for c in best if c not in have]
    word = "column" if len(missing) == 1 else f"columns {', '.join(missing)}"
    raise InputError(f"missing {word}, required for a {spec.label} file (it needs "
                     f"{spec.describe()})", file=path, row=row, column=missing[0])


def _parse_body(path, names, body, rows, dialect, *, keep=None, text_only=False):
    """The data as a frame: ``keep`` columns as float64 (text columns as str),
    or every column as text (``text_only``); every row's field count checked."""
    ncol, sep = len(names), dialect.sep
    if b'"' in body.raw:
        cells = _tokenize(path, body.text, rows, sep)
        counts = np.fromiter(map(len, cells), dtype=np.int64, count=len(cells))
    else:
        cells = None
        counts = _field_counts(body, ncol, sep)
    bad = np.flatnonzero(counts != ncol)
    if bad.size:
        i, n = bad[0], int(counts[bad[0]])
        line = body.line(i)
        raise InputError(f"has {n} field{'s' * (n != 1)}, the header has {ncol}"
                         f"{_count_hint(line, n, ncol, dialect)}",
                         file=path, row=int(rows[i]), column=names[n] if n < ncol else None)
    keep = list(names) if keep is None else keep
    if cells is None and not text_only:
        dtypes = {name: (np.float64 if name in keep and name not in TEXT_COLUMNS else str)
                  for name in names}
        # bytes parse ~30 % faster than a StringIO; skipping initial spaces costs
        # another ~30 %, paid only by a file that holds spaces
        spaces = b" " in body.raw or (sep != "\t" and b"\t" in body.raw)
        try:
            frame = pd.read_csv(io.BytesIO(body.raw), sep=sep, decimal=dialect.decimal,
                                header=None, names=names, dtype=dtypes, usecols=keep,
                                keep_default_na=False, na_values=["", *_NAN_WORDS],
                                skipinitialspace=spaces, skip_blank_lines=False, engine="c",
                                encoding="utf-8")
            if len(frame) == len(rows):
                return frame[keep]
        except Exception:  # any parser failure: read again to say where
            pass
    if cells is None:
        try:
            text = pd.read_csv(io.BytesIO(body.raw), sep=sep, encoding="utf-8", header=None,
                               names=names, dtype=str, keep_default_na=False, na_filter=False,
                               skip_blank_lines=False, engine="c")
        except Exception as err:  # a user's file must never give a traceback
            raise InputError(f"cannot be read as CSV ({_first_line(err)})", file=path) from None
        if len(text) != len(rows):
            raise InputError("cannot be read as CSV (rows were lost while parsing)", file=path)
    else:
        text = pd.DataFrame(cells, columns=names, dtype=object)
    if text_only:
        frame = pd.DataFrame({n: _decimal_point(text[n].astype(str).str.strip(), dialect)
                              for n in names})
        return frame.set_axis(pd.Index(rows, name="row"))
    return pd.DataFrame({name: text[name].astype(str).str.strip() if name in TEXT_COLUMNS
                         else parse_numbers(path, name, text[name], rows,
                                            decimal=dialect.decimal)
                         for name in keep})


def _field_counts(body, ncol, sep) -> np.ndarray:
    """Number of fields of each line of ``body``.

    The common case, every line with ``ncol - 1`` separators, is verified from
    the positions alone (the k-th separator of line i lies between newlines
    i − 1 and i); only a file that fails is counted line by line.
    """
    ends = body.ends
    seps = np.flatnonzero(body.bytes == ord(sep))
    k = ncol - 1
    if k == 0:
        if seps.size == 0:
            return np.full(ends.size, ncol)
    elif seps.size == k * ends.size:
        grid = seps.reshape(ends.size, k)
        if (grid[:, -1] < ends).all() and (grid[1:, 0] > ends[:-1]).all():
            return np.full(ends.size, ncol)
    return np.diff(np.searchsorted(seps, ends), prepend=0) + 1


def _count_hint(line, n, ncol, dialect) -> str:
    if dialect.sep == "," and n > ncol and _DIGIT_COMMA_DIGIT.search(line):
        return (" (decimal commas in a comma-separated file? save it with decimal points, "
                "or with ';' between columns)")
    other = next((s for s in ";\t|" if s in line and s != dialect.sep), None)
    if other:
        return f" (fields separated by {other!r}? the header uses {dialect.sep!r})"
    return ""


def _decimal_point(cells: pd.Series, dialect) -> pd.Series:
    """Numeric cells written with a decimal comma, rewritten with a point."""
    if dialect.decimal != ",":
        return cells
    numeric = cells.str.fullmatch(_COMMA_NUMBER.pattern)
    return cells.where(~numeric, cells.str.replace(",", ".", regex=False))


def _tokenize(path, body: str, rows, sep) -> list:
    """Cells of a file with quoted fields, by the csv module (slow, exact)."""
    lines = body.split("\n")
    reader = csv.reader(lines, delimiter=sep, strict=True, skipinitialspace=True)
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


def _converted_text(path, field, cells, rows, factor) -> pd.Series:
    """A design's text column given in another unit, as text in the column's own unit.

    A design's cells stay text (``janssen simulate`` copies them), so a column given
    in another unit is converted here as a measurement's is, and written back with
    15 significant digits (a double's decimal precision: ``0.077`` m is ``77`` mm).
    Empty cells stay empty; a cell that is not a number is an error naming ``field``.
    """
    values = parse_numbers(path, field, cells, rows) * factor
    return pd.Series(["" if np.isnan(v) else f"{v:.15g}" for v in values], index=cells.index)


def parse_numbers(path, name, strings, rows, *, decimal=".") -> np.ndarray:
    """Float64 values of a text column; a cell that is not a number is an error.

    Empty cells and ``nan`` give NaN (whether NaN is allowed is the caller's
    rule). With ``decimal=","`` a cell must use the comma (``0,5``); a cell
    with a decimal point in such a file is refused, as it may be a
    thousands separator (``1.234,5``).
    """
    stripped = pd.Series(strings).astype(str).str.strip()
    if decimal == ",":
        pointed = stripped.str.contains(".", regex=False)
        if pointed.any():
            i = int(np.flatnonzero(pointed.to_numpy())[0])
            raise InputError(f"'{stripped.iloc[i]}' has a decimal point in a file with "
                             "decimal commas (a thousands separator?); export the file "
                             "with one decimal mark and no thousands separators",
                             file=path, row=int(rows[i]), column=name)
        stripped = stripped.str.replace(",", ".", regex=False)
    values = pd.to_numeric(stripped, errors="coerce").to_numpy(dtype=np.float64)
    suspect = np.flatnonzero(np.isnan(values))
    if suspect.size:
        words = stripped.iloc[suspect]
        ok = (words == "") | words.isin(_NAN_WORDS)
        for i in suspect[~ok.to_numpy()]:
            cell = stripped.iloc[i]
            if not _NUMBER.fullmatch(cell):
                hint = next((f"; fields separated by '{s}'? use commas" for s in ";\t|"
                             if s in cell), "")
                if name in _WORD_HINTS:
                    hint = f"; {_WORD_HINTS[name]}"
                if decimal == "." and _COMMA_NUMBER.fullmatch(cell):
                    hint = ("; a decimal comma? save the file with decimal points, or with "
                            "';' between columns")
                raise InputError(f"'{cell}' is not a number{hint}", file=path,
                                 row=int(rows[i]), column=name)
            values[i] = float(cell)
    return values


#: What a numeric column holds, for a cell written as a word ("up", "push").
_WORD_HINTS = {"direction": "direction is +1 (piston pushed up, ε = +1) or -1 (piston "
                            "moved down, ε = -1)"}


def _first_line(err) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


# -------------------------------------------------------------------- checking

def _check(path, spec, frame, rows, body, dialect, percent, names, units) -> pd.DataFrame:
    """Apply every rule of DESIGN.md §3 to the known columns."""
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
        if name in spec.missing_ok:
            allowed = True
        else:
            allowed = steady if name in _EMPTY_WHEN_STEADY else False
        bad = np.flatnonzero(~np.isfinite(v) & ~(np.isnan(v) & allowed))
        if bad.size:
            fail(bad[0], name, _not_finite(body, dialect, names.index(name), bad[0],
                                           name in required))
        check_cells(path, name, v, rows, signed=name in spec.signed, unit=units.get(name))
    _check_columns(frame, steady, fail, percent)
    return frame


def _check_columns(frame, steady, fail, percent):
    """Rules on a whole column or between columns."""
    if "rh_pct" in frame and "rh_pct" not in percent:
        rh = frame["rh_pct"].to_numpy()
        finite = rh[np.isfinite(rh)]
        if finite.size and 0 < finite.max() <= 1:
            fail(0, "rh_pct", "every relative humidity is within [0, 1]: a fraction? "
                              "multiply by 100; if these are percent (a dry run, RH <= 1 %), "
                              "name the column rh_pct_dry")
    if "sensor_height_mm" in frame:
        sensor, height = frame["sensor_height_mm"].to_numpy(), frame["height_mm"].to_numpy()
        bad = np.flatnonzero(~(sensor < height))
        if bad.size:
            i = bad[0]
            fail(i, "sensor_height_mm", f"sensor height {sensor[i]:g} mm is not below the "
                                        f"column height {height[i]:g} mm (the sensor must be "
                                        "under the free surface, 0 ≤ z < H)")
    if "tilt_deg" in frame:
        tilt = frame["tilt_deg"].to_numpy()
        if tilt.max() < math.pi / 2:
            fail(0, "tilt_deg", "every tilt is below π/2: looks like radians, expected degrees")
    if "force_max_N" in frame and "force_min_N" in frame:
        high, low = frame["force_max_N"].to_numpy(), frame["force_min_N"].to_numpy()
        bad = np.flatnonzero(~steady & ~(high > low))
        if bad.size:
            i = bad[0]
            fail(i, "force_max_N", f"force_max_N {high[i]:g} N is not above force_min_N "
                                   f"{low[i]:g} N (the force at slip must exceed the force "
                                   "after it)")
    if "time_s" in frame:
        t = frame["time_s"].to_numpy()
        given = np.flatnonzero(np.isfinite(t))
        back = np.flatnonzero(np.diff(t[given]) <= 0)
        if back.size:
            i, before = given[back[0] + 1], given[back[0]]
            fail(i, "time_s", f"time_s not increasing: {t[i]:g} s after {t[before]:g} s")
    for name in PER_FILE_COLUMNS:
        if name in frame:
            values = frame[name].to_numpy()
            differs = np.flatnonzero(values != values[0])
            if differs.size:
                i = differs[0]
                fail(i, name, f"{name} {values[i]:g} differs from the first row's "
                              f"{values[0]:g}: one spring and one load per file (split it)")
    if "friction_force_N" in frame and "normal_force_N" in frame:
        mu = frame["friction_force_N"].to_numpy() / frame["normal_force_N"].to_numpy()
        bad = np.flatnonzero((mu <= 0) | (mu >= 2))
        if bad.size:
            fail(bad[0], "friction_force_N", f"friction_force_N / normal_force_N = "
                                             f"{mu[bad[0]]:g} is outside (0, 2)")


def _check_stick_rows_start(path, frame, header_row):
    """A stickslip file without ``force_min_N`` must hold steady rows only.

    A stick-slip row's loading starts from the force after the previous slip, an
    observation of the fitted F_min level; a steady row has none (its empty cells
    are allowed by ``_EMPTY_WHEN_STEADY``). So the column may be absent only when
    every row is steady.
    """
    if "force_min_N" in frame:
        return
    steady = frame["regime"].eq("steady").to_numpy() if "regime" in frame else \
        np.zeros(len(frame), dtype=bool)
    if not steady.all():
        raise InputError("missing column, required for a stickslip file's stick-slip rows "
                         "(the force after the slip; only a file whose rows are all steady "
                         "may leave it out)", file=path, row=header_row, column="force_min_N")


def _not_finite(body, dialect, j, i, required) -> str:
    """Why cell (i, j) of the file is not a finite number, in words."""
    fields = next(csv.reader([body.line(i)], delimiter=dialect.sep,
                             skipinitialspace=True))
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


def _benchmark(n_rows=1_000_000, repeats=5):
    """Time :func:`read_table` on a ``n_rows`` trace (4 columns), best of ``repeats``."""
    t = np.arange(n_rows) * 1e-3
    columns = np.column_stack([t, 5.0 + 0.1 * np.sin(t), np.ones(n_rows), np.full(n_rows, 77.0)])
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "trace.csv"
        np.savetxt(path, columns, delimiter=",", fmt="%.6f", comments="",
                   header="time_s,force_N,velocity_um_s,height_mm")
        best = math.inf
        for _ in range(repeats):
            start = time.perf_counter()
            read_table(path)
            best = min(best, time.perf_counter() - start)
    print(f"read_table: {n_rows} rows x 4 columns in {best:.3f} s (best of {repeats})")


if __name__ == "__main__":
    _benchmark()
