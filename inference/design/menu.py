"""The menu of candidate measurements: read from a CSV, or the default one.

A menu CSV has one row per candidate: ``scene`` (text), that scene's design columns
(:data:`SCENE_COLUMNS`; the cells of the columns a row's scene does not use left
empty), ``repeats`` (rows the candidate adds, default 1) and an optional ``cost_h``
(lab hours, overriding :mod:`.cost`). It is read by the project's one reader
(:func:`janssen.inference.simulation.read_design`: delimiters, decimal commas, units
in headers, near-miss names) and its cells checked by the measurement files' rules
(:func:`janssen.inference.reading.check_cells`). Bad menus give one line naming the
file, row and column (exit 2).

Without a menu, :func:`default_menu` spans the apparatus ranges (DESIGN.md §1:
5 nm/s–100 µm/s, RH 10–80 %, heights up to the fitted column's) for the fitted files'
scenes, plus a slider and a wall normal-stress sensor.
"""

import numpy as np

from ..errors import InputError

__all__ = ["SCENES", "DEFAULT_STICK_HEIGHT_MM", "SCENE_COLUMNS", "REQUIRED_CELLS", "read_menu",
           "default_menu", "DEFAULT_VELOCITIES_UM_S",
           "DEFAULT_RH_PCT", "label"]

#: Scenes a menu row may name (:mod:`.candidates` simulates each).
SCENES = ("column", "slider", "wall_stress", "static_janssen", "tripod", "stickslip")

#: Column height of a candidate without ``height_mm`` (the paper's 380 g column) [mm].
DEFAULT_STICK_HEIGHT_MM = 77.0

#: Design columns each scene reads (its other cells must be empty).
SCENE_COLUMNS = {
    "column": ("velocity_um_s", "rh_pct", "height_mm", "direction"),
    "slider": ("velocity_um_s", "rh_pct"),
    "wall_stress": ("velocity_um_s", "rh_pct", "height_mm", "sensor_height_mm", "direction"),
    "static_janssen": ("height_mm", "direction"),
    "tripod": (),
    "stickslip": ("velocity_um_s", "rh_pct", "height_mm"),
}
#: Columns a row of each scene must fill.
REQUIRED_CELLS = {"column": ("velocity_um_s",), "slider": ("velocity_um_s",),
            "wall_stress": ("velocity_um_s", "sensor_height_mm"),
            "static_janssen": ("height_mm",), "tripod": (), "stickslip": ("velocity_um_s",)}
_EVERY = ("scene", "repeats", "cost_h")

#: Velocities of the default menu [µm/s]: the apparatus' 5 nm/s to 100 µm/s.
DEFAULT_VELOCITIES_UM_S = (0.005, 0.03, 0.2, 1.0, 5.0, 20.0, 100.0)
#: Humidities of the default menu's humidity candidates [%].
DEFAULT_RH_PCT = (10.0, 80.0)


def _cells(frame, name):
    # the reader's number rules, then the measurement files' cell rules (sign, range)
    from ..reading import check_cells, parse_numbers

    file = frame.attrs.get("file")
    rows = np.asarray(frame.index)
    values = parse_numbers(file, name, frame[name].astype(str), rows)
    check_cells(file, name, values, rows, unit=frame.attrs.get("units", {}).get(name))
    return values, rows


def read_menu(path) -> list:
    """Candidates of a menu CSV, in its order: one dict per row (``scene``, its design
    values, ``repeats``, and ``cost_h`` where given).

    Raises
    ------
    InputError
        No ``scene`` column, an unknown scene, a column no scene reads, a required
        cell empty, a cell filled that the row's scene does not read, a value the
        reader's rules refuse, ``repeats`` not a positive integer, ``cost_h``
        negative, a sensor at or above the column's top.
    """
    # pandas-bearing (the reader): imported when a menu is read
    from ..simulation import read_design

    frame = read_design(path)
    file = frame.attrs.get("file")
    if "scene" not in frame.columns:
        raise InputError("a menu needs a 'scene' column (one of " + ", ".join(SCENES) + ")",
                         file=file, column="scene")
    known = {*_EVERY, *(c for cols in SCENE_COLUMNS.values() for c in cols)}
    for name in frame.columns:
        if name not in known:
            raise InputError(f"no menu scene reads this column (known: "
                             f"{', '.join(sorted(known))})", file=file, column=name)
    numbers = {name: _cells(frame, name) for name in frame.columns if name != "scene"}
    menu = []
    for i, row in enumerate(frame.index):
        scene = str(frame["scene"].iloc[i]).strip()
        if scene not in SCENES:
            raise InputError(f"unknown scene {scene!r}; a menu offers {', '.join(SCENES)}",
                             file=file, row=int(row), column="scene")
        cand = {"scene": scene}
        for name, (values, _) in numbers.items():
            x = values[i]
            used = name in SCENE_COLUMNS[scene] or name in _EVERY
            if not used and np.isfinite(x):
                raise InputError(f"a {scene} row does not read {name}: leave it empty",
                                 file=file, row=int(row), column=name)
            if used and np.isfinite(x):
                cand[name] = float(x)
        for name in REQUIRED_CELLS[scene]:
            if name not in cand:
                raise InputError(f"a {scene} row needs {name}", file=file, row=int(row),
                                 column=name)
        _check_row(cand, file, int(row))
        menu.append(cand)
    if not menu:
        raise InputError("the menu has no rows", file=file)
    return menu


def _check_row(cand, file, row):
    repeats = cand.get("repeats", 1.0)
    if not (repeats >= 1 and float(repeats).is_integer()):
        raise InputError(f"repeats must be a positive integer, got {repeats:g}", file=file,
                         row=row, column="repeats")
    cand["repeats"] = int(repeats)
    if cand.get("cost_h", 0.0) < 0:
        raise InputError(f"cost_h must be >= 0, got {cand['cost_h']:g}", file=file, row=row,
                         column="cost_h")
    if "direction" in cand and cand["direction"] not in (1.0, -1.0):
        raise InputError(f"direction must be +1 or -1, got {cand['direction']:g}", file=file,
                         row=row, column="direction")
    height = cand.get("height_mm", DEFAULT_STICK_HEIGHT_MM)
    if "sensor_height_mm" in cand and not 0 <= cand["sensor_height_mm"] < height:
        raise InputError(f"the sensor at {cand['sensor_height_mm']:g} mm is not inside the "
                         f"column (0 to {height:g} mm)", file=file, row=row,
                         column="sensor_height_mm")


def _column_height(block) -> float:
    """The fitted flowing column's height [mm] (column, else stick-slip rows; the
    tallest), else the tallest static Janssen filling, else the paper's 77 mm."""
    for kinds in (("column", "stickslip"), ("static_janssen",)):
        heights = [block.data_conditions.get(k, {}).get("height_mm", [0, 0])[1]
                   for k in kinds]
        if max(heights) > 0:
            return max(heights)
    return DEFAULT_STICK_HEIGHT_MM


def default_menu(block, kinds) -> list:
    """The default menu for fitted files of ``kinds`` (module docstring).

    Velocities :data:`DEFAULT_VELOCITIES_UM_S` for the driven scenes (the fitted
    column and stick-slip scenes, a slider, a wall normal-stress sensor at mid-height
    of the fitted column), at the data's humidity, plus RH :data:`DEFAULT_RH_PCT` at
    V_ref for column and slider; static Janssen heights up to the fitted column's;
    one tripod run of 5 tilts when a tripod file is fitted. Repeats: 3 rows (2 stick-
    slip cycles).
    """
    kinds = set(kinds)
    height = _column_height(block)
    rh = {scene: block.data_conditions.get(scene, {}).get(
        "rh_pct_median", block.reference.get(scene, {}).get("rh_pct", 40.0))
        for scene in ("column", "slider", "stickslip")}
    menu = []
    if "stickslip" in kinds:
        menu += [{"scene": "stickslip", "velocity_um_s": v, "rh_pct": rh["stickslip"],
                  "height_mm": height, "repeats": 2} for v in DEFAULT_VELOCITIES_UM_S]
    if "column" in kinds:
        menu += [{"scene": "column", "velocity_um_s": v, "rh_pct": rh["column"],
                  "height_mm": height, "direction": 1.0, "repeats": 3}
                 for v in DEFAULT_VELOCITIES_UM_S]
        menu += [{"scene": "column", "velocity_um_s": 1.0, "rh_pct": r, "height_mm": height,
                  "direction": 1.0, "repeats": 3} for r in DEFAULT_RH_PCT]
    menu += [{"scene": "slider", "velocity_um_s": v, "rh_pct": rh["slider"], "repeats": 3}
             for v in DEFAULT_VELOCITIES_UM_S]
    menu += [{"scene": "slider", "velocity_um_s": 1.0, "rh_pct": r, "repeats": 3}
             for r in DEFAULT_RH_PCT]
    menu += [{"scene": "wall_stress", "velocity_um_s": v, "rh_pct": rh["column"],
              "height_mm": height, "sensor_height_mm": round(height / 2, 1),
              "direction": 1.0, "repeats": 3} for v in DEFAULT_VELOCITIES_UM_S]
    if "static_janssen" in kinds:
        top = max(height, block.data_conditions.get("static_janssen", {}).get(
            "height_mm", [0, 0])[1], 20.0)
        menu += [{"scene": "static_janssen", "height_mm": round(h, 1), "direction": -1.0,
                  "repeats": 3} for h in np.unique(np.round(np.geomspace(10.0, top, 4), 1))]
    if "tripod" in kinds:
        menu.append({"scene": "tripod", "repeats": 5})
    return menu


def label(cand) -> str:
    """A short text of a candidate's conditions (for the report)."""
    parts = [cand["scene"]]
    for name, unit in (("velocity_um_s", "µm/s"), ("rh_pct", "% RH"), ("height_mm", "mm"),
                       ("sensor_height_mm", "mm sensor")):
        if name in cand:
            parts.append(f"{cand[name]:g} {unit}")
    if "direction" in cand:
        parts.append(f"ε={int(cand['direction']):+d}")
    parts.append(f"×{int(cand.get('repeats', 1))}")
    return " ".join(parts)

