"""Friction values at stated conditions (DESIGN.md §3, "Reported quantities name
their conditions").

A friction level is a value at a velocity, a humidity and (for static
friction) a stick time. ``mu_d_ref`` is µd at ``V_ref`` and ``RH_ref`` only
where the model holds the slopes ``b`` and ``c_rh`` that carry it there; a
column at one velocity and one RH holds neither, and its ``mu_d_ref`` is µd
at the data's conditions. This module says, for each reported level, which
conditions it refers to and the name that does not claim more
(:func:`parameter_conditions`), and evaluates µd, p = K·µd and µs(t) per
posterior draw at the user's conditions (``janssen fit --at``,
:func:`quantities_at`) with the forward functions of :mod:`janssen.models`.
α, its local exponent and V_c come from :mod:`.aging`. The functions take
plain arrays and frames; :mod:`.fitting` wires them in (:func:`report`).
"""

import math

import numpy as np
from janssen.models.friction import (
    aging_rate_at,
    humidity_law_at,
    humidity_offset,
    mu_dynamic,
    mu_static_aged,
)
from janssen.models.scenes import PRODUCTS

from .aging import derived_quantities
from .errors import UsageError
from .summary import draw_summary, format_table

__all__ = ["VARIABLES", "LEVELS", "RENAMED_AT_DATA", "parse_at", "check_at",
           "row_values", "reference_values", "parameter_conditions",
           "resolve_conditions", "quantities_at", "report", "describe", "table_notes",
           "format_conditions", "SAME_VALUE_RTOL", "DEPENDS_ON"]

#: Condition variables of ``--at`` and their units.
VARIABLES = {"velocity_um_s": "µm/s", "rh_pct": "%", "stick_time_s": "s"}

#: Level parameters: the scene kind whose rows they describe and, per condition
#: variable, the slope that carries the level from the reference value to
#: others (``None``: no such slope exists in the model).
LEVELS = {
    "mu_d_ref": ("column", {"velocity_um_s": "b", "rh_pct": "c_rh"}),
    "p": ("column", {"velocity_um_s": "b", "rh_pct": "c_rh"}),
    "mu_ref_slider": ("slider", {"velocity_um_s": "b_slider", "rh_pct": "c_rh_slider"}),
    "mu_s0": ("stickslip", {"stick_time_s": "beta_s", "rh_pct": "c_rh_s"}),
    "p_s0": ("stickslip", {"stick_time_s": "beta_s", "rh_pct": "c_rh_s"}),
    "beta_s": ("stickslip", {"rh_pct": "c_rh_beta_s"}),
    "q_s": ("stickslip", {"rh_pct": "c_rh_beta_s"}),
    "mu_s0_slider": ("slider_stickslip", {"stick_time_s": "beta_s_slider", "rh_pct": None}),
    "f_min": ("stickslip", {"velocity_um_s": "f_min_slope"}),
}

#: A level whose name claims a reference (V_ref, t = 1 s) that its data never
#: saw (the slope is not held) is reported under the plain name: ``(variable, name)``.
RENAMED_AT_DATA = {
    "mu_d_ref": ("velocity_um_s", "mu_d"),
    "mu_ref_slider": ("velocity_um_s", "mu_slider"),
    "mu_s0": ("stick_time_s", "mu_s"),
    "p_s0": ("stick_time_s", "p_s"),
    "mu_s0_slider": ("stick_time_s", "mu_s_slider"),
}

#: The condition variables each quantity of :func:`quantities_at` depends on.
DEPENDS_ON = {"mu_d": ("velocity_um_s", "rh_pct"), "p": ("velocity_um_s", "rh_pct"),
              "mu_slider": ("velocity_um_s", "rh_pct"), "mu_s": ("stick_time_s", "rh_pct"),
              "p_s": ("stick_time_s", "rh_pct"), "mu_s_slider": ("stick_time_s",)}

#: Two condition values closer than this (relative) are the same (a CSV's
#: ``16`` and ``--at velocity_um_s=16.0``).
SAME_VALUE_RTOL = 1e-9
def parse_at(texts) -> list:
    """``--at`` texts into condition sets.

    Two forms, which may be mixed:

    - ``--at NAME=VALUE`` options, one pair each, combine: every name's values
      (in the order given) form a list and the sets are their product, so
      ``--at velocity_um_s=16 --at rh_pct=42`` is the one set (16 µm/s, 42 %)
      of DESIGN.md §6, and ``--at velocity_um_s=16 --at velocity_um_s=100
      --at rh_pct=42`` the two sets (16, 42) and (100, 42);
    - ``--at NAME=VALUE,NAME=VALUE...`` (several pairs in one option) is one
      set as written.

    A variable a set does not name takes the data's median
    (:func:`resolve_conditions`).

    Raises
    ------
    UsageError
        On an unknown name, a repeated name within one set, a value that is not a
        number, a velocity or stick time that is not positive, an RH outside [0, 100].
    """
    explicit, singles = [], {}
    for text in texts or ():
        conditions = _condition_set(text)
        if len(conditions) > 1:
            explicit.append(conditions)
        else:
            (name, number), = conditions.items()
            values = singles.setdefault(name, [])
            if number not in values:
                values.append(number)
    sets = list(explicit)
    if singles:
        grid = [{}]
        for name, values in singles.items():
            grid = [{**g, name: v} for g in grid for v in values]
        sets += grid
    return sets


def _condition_set(text) -> dict:
    """``{name: value}`` of one ``--at NAME=VALUE[,NAME=VALUE...]`` text."""
    conditions = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise UsageError(f"--at {text!r}: expected NAME=VALUE[,NAME=VALUE...]")
        if name not in VARIABLES:
            raise UsageError(f"--at {text!r}: unknown condition {name!r}; known: "
                             f"{', '.join(VARIABLES)}")
        if name in conditions:
            raise UsageError(f"--at {text!r}: {name} given twice in one set (repeat --at "
                             "for another value)")
        try:
            number = float(value)
        except ValueError:
            raise UsageError(f"--at {text!r}: {name}={value!r} is not a number") from None
        if not math.isfinite(number) or (name != "rh_pct" and number <= 0):
            raise UsageError(f"--at {text!r}: {name} must be a positive number")
        if name == "rh_pct" and not 0 <= number <= 100:
            raise UsageError(f"--at {text!r}: rh_pct must be in [0, 100]")
        conditions[name] = number
    return conditions


def check_at(requested, held, rows, constants) -> None:
    """Refuse, before sampling, a condition set at which the model reports nothing.

    ``held``: the parameters the model holds (free or fixed). A set is refused
    when every quantity of the model is out of its reach there (a velocity asked
    of a column at one velocity, which holds no ``b``); one line, exit 2.
    """
    if not requested:
        return
    placeholders = {name: np.zeros(1) for name in held}
    for wanted in requested:
        conditions, _ = resolve_conditions(wanted, rows)
        quantities, missing = quantities_at(conditions, placeholders, rows, constants)
        if not quantities:
            reasons = "; ".join(f"{k}: {why}" for k, why in missing.items()) \
                or "the model holds no friction level"
            raise UsageError(f"--at {describe(wanted)}: nothing to report there ({reasons})")


def row_values(frames, *, stiffness_N_m) -> dict:
    """``{kind: {variable: values}}`` of the data's rows (finite values only).

    Parameters
    ----------
    frames : dict of DataFrame
        The rows of each scene kind (``column``, ``stickslip``, ...).
    stiffness_N_m : float
        Probe stiffness ``k`` [N/m] for stick times ``(F_max − F_min)/(kV)`` of
        stick-slip rows without ``t_stick_s`` (slider rows carry their own ``k``).

    Stick times come from the rows that stick (not the steady ones).
    """
    out = {}
    for kind, f in frames.items():
        values = {}
        for name in ("velocity_um_s", "rh_pct"):
            if name in f:
                x = f[name].to_numpy(float)
                values[name] = x[np.isfinite(x)]
        if "force_max_N" in f:
            stick = f["force_max_N"].notna().to_numpy()
            if "regime" in f:
                stick = stick & ~f["regime"].eq("steady").to_numpy()
            rows = f[stick]
            if "t_stick_s" in rows:
                t = rows["t_stick_s"].to_numpy(float)
            else:
                k = rows["stiffness_N_m"].to_numpy(float) if "stiffness_N_m" in rows \
                    else stiffness_N_m
                t = ((rows["force_max_N"] - rows["force_min_N"]).to_numpy(float)
                     / (k * rows["velocity_um_s"].to_numpy(float) * 1e-6))
            values["stick_time_s"] = t[np.isfinite(t) & (t > 0)]
        out[kind] = values
    return out


def reference_values(constants) -> dict:
    """The reference of each condition variable: ``V_ref``, ``RH_ref`` and ``t = 1 s``."""
    return {"velocity_um_s": constants.v_ref_um_s, "rh_pct": constants.rh_ref_pct,
            "stick_time_s": 1.0}


def _one_value(x):
    """The value all of ``x`` share, else None (several values, or none)."""
    if x is None or x.size == 0:
        return None
    return float(x[0]) if np.allclose(x, x[0], rtol=SAME_VALUE_RTOL, atol=0) else None


def parameter_conditions(names, held, rows, constants) -> dict:
    """The conditions each reported level refers to, and its honest name.

    Parameters
    ----------
    names : list of str
        Reported parameters.
    held : collection of str
        Parameters the model holds, free or fixed (a slope held carries the level
        to its reference).
    rows : dict
        :func:`row_values`.
    constants : Constants
        Supplies the references ``V_ref`` and ``RH_ref``.

    Returns
    -------
    dict
        ``{name: {"reads_as", "conditions", "source"}}`` for each level in
        ``names``: ``conditions`` maps each variable to its value (None where
        the data do not record it, or vary without a slope in the model: their
        rows' own values), ``source`` to ``"reference"`` or ``"data"``, and
        ``reads_as`` is the name the level is reported under (:data:`RENAMED_AT_DATA`).
    """
    refs = reference_values(constants)
    out = {}
    for name in names:
        if name not in LEVELS:
            continue
        kind, slopes = LEVELS[name]
        data = rows.get(kind, {})
        conditions, source = {}, {}
        for variable, slope in slopes.items():
            if slope is not None and slope in held:
                conditions[variable], source[variable] = refs[variable], "reference"
            else:
                conditions[variable], source[variable] = _one_value(data.get(variable)), "data"
        renamed = RENAMED_AT_DATA.get(name)
        reads_as = renamed[1] if renamed and source[renamed[0]] == "data" else name
        out[name] = {"reads_as": reads_as, "conditions": conditions, "source": source}
    return out


def resolve_conditions(requested, rows) -> tuple:
    """A full condition set: ``requested`` with the missing variables at the data's
    median (over the rows of every scene that records them).

    Returns
    -------
    conditions : dict
        ``{variable: value}`` for every variable some rows record (or requested).
    notes : list of str
        One per requested value outside the data's range (an extrapolation).
    """
    conditions, notes = {}, []
    for variable, unit in VARIABLES.items():
        seen = [v[variable] for v in rows.values() if variable in v and v[variable].size]
        pooled = np.concatenate(seen) if seen else np.empty(0)
        if variable in requested:
            value = requested[variable]
            if pooled.size and not (pooled.min() * (1 - SAME_VALUE_RTOL) <= value
                                    <= pooled.max() * (1 + SAME_VALUE_RTOL)):
                notes.append(f"{variable}={value:g} lies outside the data's "
                             f"{pooled.min():g}–{pooled.max():g} {unit}: an extrapolation")
            conditions[variable] = value
        elif pooled.size:
            conditions[variable] = float(np.median(pooled))
    return conditions, notes


def _out_of_reach(variable, value, slope, values, recorded):
    """Why a level cannot be taken to ``variable = value``, else None.

    With its slope in the model (``slope`` in ``values``) a level reaches any
    value; without it, only the one value its rows share (``recorded``): a
    slope would be needed to move it anywhere else.
    """
    if value is None or (slope is not None and slope in values):
        return None
    if recorded is None or recorded.size == 0:
        return f"its data record no {variable}"
    at = _one_value(recorded)
    if at is not None and math.isclose(value, at, rel_tol=SAME_VALUE_RTOL):
        return None
    seen = f"at one {variable}, {at:g}" if at is not None else f"over several {variable}"
    return (f"the model holds no {slope or 'slope in ' + variable} (its data are {seen}), "
            f"so {variable}={value:g} is out of its reach")


def quantities_at(conditions, values, rows, constants) -> tuple:
    """Per-draw friction quantities at one condition set.

    Parameters
    ----------
    conditions : dict
        From :func:`resolve_conditions`.
    values : dict
        ``{name: draws}`` of the posterior (1-D arrays, all of one length) and the
        fixed parameters (floats); a slope absent here is not in the model.
    rows : dict
        :func:`row_values`.
    constants : Constants

    Returns
    -------
    quantities : dict
        ``{name: draws}``: ``mu_d`` and ``p = K·µd`` of the column (eq. of
        DESIGN.md §2, :func:`janssen.models.mu_dynamic`), ``mu_slider`` of the
        slider, ``mu_s`` and ``p_s = K·µs`` at ``stick_time_s`` of the stick-slip
        column (:func:`janssen.models.mu_static_aged`), ``mu_s_slider`` of a
        slider on a spring.
    missing : dict
        ``{name: reason}`` for a quantity of the model these conditions are out of
        reach of (a variable moved without the slope that would carry it).
    """
    out, missing = {}, {}

    def reach(name, kind, slopes):
        for variable, slope in slopes.items():
            reason = _out_of_reach(variable, conditions.get(variable), slope, values,
                                   rows.get(kind, {}).get(variable))
            if reason:
                missing[name] = reason
                return False
        return True

    v, rh = conditions.get("velocity_um_s"), conditions.get("rh_pct")
    t = conditions.get("stick_time_s")
    d_rh = humidity_offset(rh, constants=constants)
    if "mu_d_ref" in values and reach("mu_d", *LEVELS["mu_d_ref"]):
        # Without b the level is at the data's velocity, which reach() has matched
        # to v: the law's velocity term is then b = 0 times a log of V/V_ref.
        mu = mu_dynamic(v if v is not None else constants.v_ref_um_s,
                        rh if "c_rh" in values else None, mu_ref=values["mu_d_ref"],
                        b=values.get("b", 0.0), c_rh=values.get("c_rh", 0.0),
                        constants=constants)
        out["mu_d"] = mu
        if "K" in values:
            out["p"] = values["K"] * mu
    if "mu_ref_slider" in values and reach("mu_slider", *LEVELS["mu_ref_slider"]):
        out["mu_slider"] = mu_dynamic(
            v if v is not None else constants.v_ref_um_s,
            rh if "c_rh_slider" in values else None, mu_ref=values["mu_ref_slider"],
            b=values.get("b_slider", 0.0), c_rh=values.get("c_rh_slider", 0.0),
            constants=constants)
    if "mu_s0" in values and reach("mu_s", *LEVELS["mu_s0"]):
        # µs0 and βs at RH: the scene's own humidity laws (models/scene_stickslip.py),
        # βs clipped at 0 as the likelihood clips it.
        mu = mu_static_aged(t if t is not None else 1.0,
                            mu_s0=humidity_law_at(d_rh, value=values["mu_s0"],
                                                  c_rh=values.get("c_rh_s", 0.0)),
                            beta_s=aging_rate_at(d_rh, value=values.get("beta_s", 0.0),
                                                 c_rh=values.get("c_rh_beta_s", 0.0)))
        out["mu_s"] = mu
        if "K" in values:
            out["p_s"] = values["K"] * mu
    if "mu_s0_slider" in values and reach("mu_s_slider", *LEVELS["mu_s0_slider"]):
        out["mu_s_slider"] = mu_static_aged(t if t is not None else 1.0,
                                            mu_s0=values["mu_s0_slider"],
                                            beta_s=values.get("beta_s_slider", 0.0))
    return out, missing


def describe(conditions, source=None) -> str:
    """``V = 16 µm/s, RH = 42 %`` for a condition set.

    ``source`` (``{variable: "reference" | "data"}``) adds where each value comes
    from: "(the data's)" or "(reference)" after the whole set when all agree, else
    after each value.
    """
    symbols = {"velocity_um_s": "V", "rh_pct": "RH", "stick_time_s": "t"}
    words = {"data": "the data's", "reference": "reference"}
    shown = [v for v in conditions if v in symbols]
    kinds = {source.get(v) for v in shown} if source else set()
    mixed = len(kinds) > 1
    parts = []
    for variable in shown:
        value = conditions[variable]
        text = (f"{symbols[variable]} = {value:.4g} {VARIABLES[variable]}" if value is not None
                else f"{symbols[variable]} = the rows' own")
        if mixed and source.get(variable) in words:
            text += f" ({words[source[variable]]})"
        parts.append(text)
    text = ", ".join(parts)
    if len(kinds) == 1 and (kind := kinds.pop()) in words:
        text += f" ({words[kind]})"
    return text


def report(*, values, names, held, rows, stickslip_frame, requested, constants,
           ci_prob) -> dict:
    """Everything this module adds to a fit's report.

    Parameters
    ----------
    values : dict
        ``{name: draws}`` of the posterior (1-D, one length) and fixed values.
    names : list of str
        Reported parameters (the table's rows).
    held : collection of str
        Parameters the model holds, free or fixed.
    rows : dict
        :func:`row_values`.
    stickslip_frame : DataFrame or None
        The stick-slip rows (for ``V_c`` and the local exponent).
    requested : list of dict
        :func:`parse_at`; empty: one set at the data's median conditions.
    constants : Constants
    ci_prob : float

    Returns
    -------
    dict
        ``parameter_conditions`` (:func:`parameter_conditions`), ``at`` (one entry
        per condition set: ``conditions``, ``requested``, a :func:`draw_summary` per
        quantity, ``not_identified`` and ``notes`` where there are any),
        ``derived`` (:func:`derived_quantities`) and ``notes`` (for stderr).
    """
    out = {"parameter_conditions": parameter_conditions(names, held, rows, constants),
           "at": [], "notes": []}
    for wanted in requested or [{}]:
        conditions, notes = resolve_conditions(wanted, rows)
        quantities, missing = quantities_at(conditions, values, rows, constants)
        used = {v for q in quantities for v in DEPENDS_ON[q]}
        notes += [f"{v}={wanted[v]:g}: no quantity of this model depends on it"
                  for v in wanted if v not in used]
        entry = {"conditions": conditions, "requested": dict(wanted),
                 **{k: draw_summary(v, ci_prob) for k, v in quantities.items()}}
        if missing:
            entry["not_identified"] = missing
        if notes:
            entry["notes"] = notes
        out["at"].append(entry)
        label = describe(wanted) or "the data's median conditions"
        out["notes"] += [f"--at {label}: {n}" for n in notes]
        out["notes"] += [f"--at {label}: no {k}: {why}" for k, why in missing.items()
                         if wanted]
    out["derived"] = derived_quantities(values, rows, stickslip_frame, constants, ci_prob)
    return out


def table_notes(parameter_conditions, names) -> tuple:
    """``(labels, notes)`` of the fit table: the name each row is shown under and
    what it refers to (the conditions of a level, the factors of a product)."""
    factors = {product: name for name, product in PRODUCTS.items()}
    labels, notes = {}, {}
    for name in names:
        what = parameter_conditions.get(name)
        parts = [f"K·{factors[name]}"] if name in factors and name not in ("p", "p_s0") else []
        if what:
            labels[name] = what["reads_as"]
            parts.append(f"at {describe(what['conditions'], what['source'])}")
            if what["reads_as"] != name:
                parts.append(f"(named {name} in --set, --prior)")
        if parts:
            notes[name] = " ".join(parts)
    return labels, notes


def format_conditions(reporting, ci_prob) -> str:
    """The text under the fit table: the quantities at each condition set, then α,
    its local exponent and V_c, in the table's columns (no ESS: derived per draw)."""
    blocks = []
    for entry in reporting.get("at", []):
        rows = {k: v for k, v in entry.items() if isinstance(v, dict) and "mean" in v}
        if not rows:
            continue
        whose = "" if entry["requested"] else " (the data's median conditions)"
        blocks.append(f"\nat {describe(entry['conditions'])}{whose}:\n"
                      + format_table(rows, ci_prob))
    derived = reporting.get("derived", {})
    if derived:
        labels = {"v_c_um_s": "V_c [µm/s]"}
        notes = {k: v["note"] for k, v in derived.items()}
        blocks.append("\nderived:\n" + format_table(derived, ci_prob, labels=labels,
                                                  notes=notes))
    return "\n".join(blocks)
