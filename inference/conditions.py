"""Friction values at stated conditions (DESIGN.md §3, "Reported quantities name
their conditions").

A friction level is a value at a velocity, a humidity and (for static
friction) a stick time. ``mu_d_ref`` is µd at ``V_ref`` and ``RH_ref`` only
where the model holds the slopes ``b`` and ``c_rh`` that carry it there; a
column at one velocity and one RH holds neither, and its ``mu_d_ref`` is µd
at the data's conditions. This module says, for each reported level, which
conditions it refers to (:func:`parameter_conditions`), evaluates µd, p =
K·µd and µs(t) per posterior draw at the user's conditions (``janssen fit
--at``, :func:`quantities_at`), the local aging exponent of the strength at the
data's height (:func:`local_aging_exponent`) and the transition velocity of the
quasi-static stick-slip model (:func:`transition_velocity`). Every quantity is
computed with the forward functions of :mod:`janssen.models`; the functions
here take plain arrays and frames, and :mod:`.fitting` wires them in.
"""

import math

import numpy as np

from .errors import UsageError

__all__ = ["VARIABLES", "LEVELS", "RENAMED_AT_DATA", "VC_LABEL", "parse_at", "check_at",
           "frames_by_kind", "row_values", "reference_values", "parameter_conditions",
           "resolve_conditions", "quantities_at", "derived_quantities", "report", "describe",
           "table_notes", "format_report",
           "local_aging_exponent", "transition_velocity", "draw_summary",
           "SAME_VALUE_RTOL", "VC_SEARCH_DECADES", "VC_ITERATIONS"]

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

#: Two condition values closer than this (relative) are the same (a CSV's
#: ``16`` and ``--at velocity_um_s=16.0``).
SAME_VALUE_RTOL = 1e-9
#: V_c is searched over the data's velocities widened by this many decades each side.
VC_SEARCH_DECADES = 2.0
#: Bisection steps in log10 V for V_c (2^-60 of the search interval: below rounding).
VC_ITERATIONS = 60
#: How V_c is labelled wherever it is reported (DESIGN.md §1: the paper attributes the
#: transition to an inertial mechanism, not to the quasi-static tangency).
VC_LABEL = "quasi-static extrapolation"


def parse_at(texts) -> list:
    """``--at NAME=VALUE[,NAME=VALUE...]`` texts into condition sets.

    Each ``--at`` is one set of conditions; a variable it does not name takes
    the data's median (:func:`resolve_conditions`). ``--at velocity_um_s=16,rh_pct=42
    --at velocity_um_s=100,rh_pct=42`` asks for two sets.

    Raises
    ------
    UsageError
        On an unknown name, a repeated name within one set, a value that is not a
        number, a velocity or stick time that is not positive, an RH outside [0, 100].
    """
    sets = []
    for text in texts or ():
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
                raise UsageError(f"--at {text!r}: {name} given twice (one set per --at; "
                                 "repeat --at for another set)")
            try:
                number = float(value)
            except ValueError:
                raise UsageError(f"--at {text!r}: {name}={value!r} is not a number") from None
            if not math.isfinite(number) or (name != "rh_pct" and number <= 0):
                raise UsageError(f"--at {text!r}: {name} must be a positive number")
            if name == "rh_pct" and not 0 <= number <= 100:
                raise UsageError(f"--at {text!r}: rh_pct must be in [0, 100]")
            conditions[name] = number
        sets.append(conditions)
    return sets


def frames_by_kind(datasets) -> dict:
    """``{kind: DataFrame}``: the rows of the datasets of each kind, concatenated."""
    import pandas as pd

    kinds = {}
    for ds in datasets:
        kinds.setdefault(ds.kind, []).append(ds.frame)
    return {k: pd.concat(v, ignore_index=True) for k, v in kinds.items()}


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
    from janssen.models.friction import mu_dynamic, mu_static_aged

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
    d_rh = 0.0 if rh is None else rh - constants.rh_ref_pct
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
        # µs0 and βs at RH: the scene's humidity terms (models/scene_stickslip.py).
        mu = mu_static_aged(t if t is not None else 1.0,
                            mu_s0=values["mu_s0"] + values.get("c_rh_s", 0.0) * d_rh,
                            beta_s=values.get("beta_s", 0.0)
                            + values.get("c_rh_beta_s", 0.0) * d_rh)
        out["mu_s"] = mu
        if "K" in values:
            out["p_s"] = values["K"] * mu
    if "mu_s0_slider" in values and reach("mu_s_slider", *LEVELS["mu_s0_slider"]):
        out["mu_s_slider"] = mu_static_aged(t if t is not None else 1.0,
                                            mu_s0=values["mu_s0_slider"],
                                            beta_s=values.get("beta_s_slider", 0.0))
    return out, missing


def local_aging_exponent(*, height_m, p_s, q_s, constants):
    """Local exponent of the strength, ``d ln S / d ln t = α·D(x)`` [-].

    ``S(t) = F₊₁(H; K µs(t))`` (eq. 1 with ``K µs(t) = p_s + q_s log10(t/t_at)``)
    grows as ``t^α`` with ``α = 2 log10(e) H K βs / R`` only for a tall column,
    where ``exprel(x) ≈ eˣ/x``; at ``x = 2 K µs H / R`` of order 1 (H = 4.3 R) the
    local slope is ``α·D(x)``, ``D = d ln exprel/dx`` (:func:`~janssen.models.dlog_exprel`).

    Parameters
    ----------
    height_m : float
        Column height ``H`` [m].
    p_s : array_like
        ``K·µs`` at the stick time where the slope is taken [-].
    q_s : array_like
        ``K·βs`` [-].
    constants : Constants
        Supplies ``R``.
    """
    from janssen.models.friction import aging_exponent_of_product
    from janssen.models.janssen import janssen_argument
    from janssen.models.special import dlog_exprel

    x = janssen_argument(height_m, p=p_s, constants=constants)
    return aging_exponent_of_product(height_m, q_s, constants.radius_m) * dlog_exprel(x)


def transition_velocity(*, p_s0, q_s, height_m, force_min_N, lo_um_s, hi_um_s, constants,
                        iterations=VC_ITERATIONS):
    """Transition velocity ``V_c`` [µm/s] of the quasi-static stick-slip model, per draw.

    ``V_c`` is where the peak gap ``max_t g(t; V)`` (``g = S(t) − F_min − kVt``,
    eqs. 2–3, :func:`~janssen.models.solve_peak_gap`) crosses 0: the column sticks
    and slips below it and slides steadily above it. ``max g`` falls with ``V``
    (the load ``kVt`` grows with ``V`` at every ``t``) as long as ``F_min`` does not
    fall with ``V``, so the root is unique and is found by bisection in ``log10 V``.
    An extrapolation of the model: the paper attributes the transition to an
    inertial mechanism (:data:`VC_LABEL`).

    Parameters
    ----------
    p_s0, q_s : array_like
        ``K·µs0`` (at the RH of interest) and ``K·βs`` per draw [-].
    height_m : float
        Column height [m].
    force_min_N : float, array_like or callable
        ``F_min`` [N]; a callable of the velocity [µm/s] for a fitted law ``F_min(V)``.
    lo_um_s, hi_um_s : float
        Search interval [µm/s].
    constants : Constants
    iterations : int
        Bisection steps.

    Returns
    -------
    ndarray
        ``V_c`` per draw; NaN where the interval does not bracket the transition
        (the model sticks at both ends, or slides at both).
    """
    from janssen.models.stick import solve_peak_gap

    p_s0, q_s = np.broadcast_arrays(np.asarray(p_s0, float), np.asarray(q_s, float))
    f_min = force_min_N if callable(force_min_N) else (lambda v: force_min_N)

    def sticks(log10_v):
        v = 10.0**log10_v
        with np.errstate(over="ignore", invalid="ignore"):
            gap = solve_peak_gap(velocity_um_s=v, force_min_N=f_min(v), height_m=height_m,
                                 p_s0=p_s0, q_s=q_s, constants=constants)[1]
        return gap > 0

    lo = np.full(p_s0.shape, math.log10(lo_um_s))
    hi = np.full(p_s0.shape, math.log10(hi_um_s))
    bracketed = sticks(lo) & ~sticks(hi)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = sticks(mid)
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return np.where(bracketed, 10.0 ** (0.5 * (lo + hi)), np.nan)


def draw_summary(draws, ci_prob) -> dict:
    """``{mean, sd, ci_low, ci_high}`` of draws (equal-tailed interval, as the table)."""
    x = np.asarray(draws, float).ravel()
    low, high = np.quantile(x, [(1 - ci_prob) / 2, (1 + ci_prob) / 2])
    return {"mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "ci_low": float(low), "ci_high": float(high)}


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


def _stickslip_setting(frame, values, constants):
    """Height [m], the F_min law (a callable of V [µm/s]) and its description."""
    from janssen.models.scenes import DEFAULT_HEIGHT_M

    height = float(frame["height_mm"].mean() * 1e-3) if "height_mm" in frame \
        else DEFAULT_HEIGHT_M
    if "f_min" in values:
        # The fitted F_min level [N] and its slope [N per decade of V/V_ref].
        level, slope = values["f_min"], values.get("f_min_slope", 0.0)

        def force_min(v):
            return level + slope * np.log10(v / constants.v_ref_um_s)

        return height, force_min, "F_min: the fitted level f_min"
    median = float(frame["force_min_N"].median())
    return height, (lambda v: median), f"F_min: the rows' median, {median:.4g} N"


def derived_quantities(values, rows, frame, constants, ci_prob) -> dict:
    """α (tall-column limit) with the local exponent beside it, and ``V_c``.

    Parameters
    ----------
    values : dict
        ``{name: draws or fixed value}`` (:func:`quantities_at`).
    rows : dict
        :func:`row_values`.
    frame : DataFrame or None
        The stick-slip rows (stick and steady) of the fit.
    constants : Constants
    ci_prob : float

    Returns
    -------
    dict
        ``alpha`` and ``alpha_local`` where the model holds βs; ``v_c_um_s`` where
        the rows hold both stick-slip and steady rows. Each a :func:`draw_summary`
        with ``conditions`` and a ``note``.
    """
    from janssen.models.friction import aging_exponent_of_product, mu_static_aged

    out = {}
    if frame is None or "q_s" not in values or "p_s0" not in values:
        return out
    height, force_min, f_min_text = _stickslip_setting(frame, values, constants)
    data = rows.get("stickslip", {})
    rh = float(np.median(data["rh_pct"])) if data.get("rh_pct", np.empty(0)).size else None
    d_rh = 0.0 if rh is None else rh - constants.rh_ref_pct
    # K·µs0 and K·βs at the rows' RH (the scene's humidity terms, models/scene_stickslip.py).
    p_s0 = values["p_s0"] + values.get("q_rh_s", 0.0) * d_rh
    q_s = values["q_s"] + values.get("q_rh_beta_s", 0.0) * d_rh
    alpha = aging_exponent_of_product(height, q_s, constants.radius_m)
    out["alpha"] = {**draw_summary(alpha, ci_prob),
                    "conditions": {"height_m": height},
                    "note": f"2 log10(e) H K βs / R, the tall-column limit at H = "
                            f"{1e3 * height:.4g} mm"}
    times = data.get("stick_time_s", np.empty(0))
    if times.size:
        t = float(np.median(times))
        local = local_aging_exponent(height_m=height,
                                     p_s=mu_static_aged(t, mu_s0=p_s0, beta_s=q_s),
                                     q_s=q_s, constants=constants)
        where = {"height_m": height, "stick_time_s": t, **({"rh_pct": rh} if rh else {})}
        out["alpha_local"] = {**draw_summary(local, ci_prob), "conditions": where,
                              "note": f"d ln S / d ln t at H = {1e3 * height:.4g} mm, "
                                      f"t = {t:.3g} s (the rows' median stick time)"}
    steady = frame["regime"].eq("steady") if "regime" in frame else frame["force_max_N"].isna()
    if steady.any() and (~steady).any():
        v = frame["velocity_um_s"].to_numpy(float)
        widen = 10.0**VC_SEARCH_DECADES
        v_c = transition_velocity(p_s0=p_s0, q_s=q_s, height_m=height, force_min_N=force_min,
                                  lo_um_s=v.min() / widen, hi_um_s=v.max() * widen,
                                  constants=constants)
        found = np.isfinite(v_c)
        summary = draw_summary(v_c[found], ci_prob) if found.sum() > 1 else {
            k: None for k in ("mean", "sd", "ci_low", "ci_high")}
        out["v_c_um_s"] = {**summary, "label": VC_LABEL,
                           "bracketed": float(found.mean()),
                           "conditions": {"height_m": height, **({"rh_pct": rh} if rh else {})},
                           "note": f"{VC_LABEL} of the model's tangency (max g = 0); "
                                   f"{f_min_text}; bracketed in {found.mean():.0%} of "
                                   "the draws"}
    return out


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
    from janssen.models.scenes import PRODUCTS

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


def format_report(reporting, ci_prob) -> str:
    """The text under the fit table: the quantities at each condition set, then α,
    its local exponent and V_c, in the table's columns (no ESS: derived per draw)."""
    from .summary import format_table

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
