"""Simulated datasets from a design and known parameters (``janssen simulate``).

A *design* is a CSV of the controlled variables of an experiment (heights,
velocities, humidities, the force after a slip); :func:`simulate` adds the
observed columns of a scene computed with the forward models of
:mod:`janssen.models` (DESIGN.md §2), optionally with measurement noise:

========== ========================================= ==============================
scene      design columns (optional in brackets)     observed columns added
========== ========================================= ==============================
column     height_mm [direction velocity_um_s        force_N = F_ε(H; K·µd(V, RH)),
           rh_pct]                                   eq. (1)
slider     velocity_um_s [rh_pct]                    mu = µ_slider(V, RH)
stickslip  velocity_um_s [height_mm rh_pct            force_min_N (the F_min level's
           force_min_N]                              observation), force_max_N,
                                                     t_stick_s, regime, eqs. (2)–(3)
slider_    velocity_um_s force_min_N stiffness_N_m   force_max_N, t_stick_s, regime
stickslip  normal_load_N                             of a slider on a spring,
                                                     S(t) = F_N µs(t)
static     tripod: any columns (e.g. ``trial``),     tilt_deg = atan(µs)
           no height_mm
static     static Janssen: height_mm [direction      force_N = F_ε(H; K·µs),
           friction]                                 ε = −1 by default
wall_      height_mm sensor_height_mm [direction     wall_stress_Pa = K·σ_zz(H − z;
stress     velocity_um_s rh_pct]                     K·µd(V, RH)) (DESIGN.md §7)
========== ========================================= ==============================

Defaults for a missing optional column: ``direction`` +1 (column) or −1
(static Janssen), ``velocity_um_s`` = V_ref and ``rh_pct`` = RH_ref (the
velocity and humidity terms vanish), ``height_mm`` = 77 mm for stick-slip
(the paper's 380 g column, H = 4.3 R).

A design column that makes a parameter matter requires that parameter:
``velocity_um_s`` needs ``b`` (column) and ``b_slider`` (slider),
``rh_pct`` needs ``c_rh`` (column) and ``c_rh_slider`` (slider). In the
stick-slip scene a humidity slope is optional: when ``c_rh_s`` (the model's
name; ``c_rh`` is the dynamic law's slope and is refused here) is given and the
design has ``rh_pct``, it acts on ``µs0`` as ``µs0 + c_rh_s·(RH − RH_ref)``;
otherwise ``mu_s0`` is µs(1 s) at the design's humidity; ``c_rh_beta_s`` acts
on βs the same way. F_min: ``--set f_min`` (and ``f_min_slope`` [N per decade],
``sigma_f_min`` [N]) gives the level ``F_min(V) = f_min + f_min_slope·log10(V/V_ref)``
of :mod:`janssen.models.scene_stickslip`, from which the stick time is solved and
whose noisy observation is written as ``force_min_N`` on the rows that slip
(empty on steady rows); a design that gives ``force_min_N`` instead fixes each
row's F_min exactly and copies it.

Noise (``noise_rel`` = REL, one standard normal draw ``z`` per row and
observed column from ``numpy.random.default_rng(seed)``):

- forces (``force_N``) and wall stresses (``wall_stress_Pa``): multiplicative
  log-normal, ``x·exp(REL·z)``;
- stick-slip, column and slider: the strength, not ``F_max``: each row's
  strength (the column's ``S(t) = F₊₁(H; K µs(t))``, the slider's ``F_N µs(t)``)
  is multiplied by ``exp(REL·z)`` before its root is solved (the cycle-to-cycle
  strength scatter of the likelihoods,
  :func:`janssen.models.scene_stickslip.column_stickslip` and ``slider_stickslip``);
  ``force_max_N`` is that root's, and a row whose strength never catches its load
  is steady (near the transition a row of either side can stick or slide: the
  regime is drawn, not decided by the design); on the slider, ``t_stick_s`` is the
  root's, so ``t = (F_max − F_min)/(kV)`` exactly, and with
  ``rho_slider_stickslip`` = ρ the rows' ``ε`` are AR(1) in row order (a record's
  cycles in time order), ``ε_i = ρ ε_{i−1} + REL·z_i`` from the stationary
  ``ε_1 = REL·z_1/√(1 − ρ²)``, as the slider's likelihood has it (REL the
  innovation scale ``sigma_slider_stickslip``);
- ``mu`` and ``tilt_deg``: additive normal with sd ``REL·x`` (relative on µ, as
  the slider's likelihood is);
- ``force_min_N`` of the F_min level: additive normal with sd ``sigma_f_min``
  [N] when it is set (even with ``--noise 0``: it is the model's own noise
  parameter), else ``REL·F_min``;
- ``t_stick_s`` of the column is read off the written forces through the
  loading law, ``t = (F_max − F_min)/(k V)``, as a stick time read off a force
  record would (the root itself where F_min is not noised); the column's
  ``z`` of the strength are drawn first, then those of ``force_min_N``, from
  one stream. With an F_min noise large against ``F_max − F_min`` a row can
  get ``F_max ≤ F_min``; it is written as drawn and the summary line on
  stderr counts such rows.

Stick-slip rows where the column slides steadily (no root of g, above the
transition) get an empty ``force_max_N`` and ``t_stick_s`` and
``regime = steady``; rows where it never slips (α ≥ 1, or a stick time beyond
the solver's horizon) get ``regime = never-slips``; the others
``regime = stick-slip``.
"""

import math

import numpy as np
import pandas as pd

from ..models import (
    PAPER,
    Constants,
    Regime,
    janssen_argument,
    janssen_force,
    mu_dynamic,
    solve_slider_stick_time,
    solve_stick_time,
)
from ..models.friction import force_min_level, humidity_law
from ..models.janssen import log_wall_stress
from ..models.model_builder import PRODUCTS
from .errors import InputError, UsageError
from .output import atomic_file
from .reading import check_cells, parse_numbers, read_table
from .settings import CONSTANTS, resolve_products, split_settings

__all__ = [
    "SIMULATED_SCENES",
    "PARAMETERS",
    "CONSTANTS",
    "OUTPUT_COLUMNS",
    "STICK_HEIGHT_MM",
    "simulate",
    "read_design",
    "parse_simulation_settings",
    "write_simulation",
]

SIMULATED_SCENES = ("column", "slider", "stickslip", "slider_stickslip", "static",
                    "wall_stress")

#: Model parameters that ``--set`` accepts (DESIGN.md §6 names).
PARAMETERS = ("K", "mu_d_ref", "b", "c_rh", "mu_s0", "beta_s", "c_rh_s", "c_rh_beta_s",
              "f_min", "f_min_slope", "sigma_f_min",
              "mu_ref_slider", "b_slider", "c_rh_slider", "mu_s_static", "mu_s0_slider",
              "beta_s_slider", "rho_slider_stickslip")

#: Products ``K × parameter`` that ``--set`` accepts instead of the parameter
#: (the names of ``janssen fit``): ``--set K=1.08 --set p=0.14`` is
#: ``mu_d_ref = 0.14/1.08``. Product name → parameter, from the models' one table
#: (:data:`janssen.models.model_builder.PRODUCTS`, parameter → product).
SETTABLE_PRODUCTS = {product: name for name, product in PRODUCTS.items()
                     if name in PARAMETERS}

#: Constants that ``--set`` accepts (fields of :class:`~janssen.models.Constants`).


#: Columns each scene adds (a design may not already hold them).
OUTPUT_COLUMNS = {
    "column": ("force_N",),
    "slider": ("mu",),
    "stickslip": ("force_max_N", "t_stick_s", "regime"),
    "slider_stickslip": ("force_max_N", "t_stick_s", "regime"),
    "static": ("tilt_deg", "force_N"),
    "wall_stress": ("wall_stress_Pa",),
}

#: Column height of the stick-slip experiments when the design gives none [mm].
STICK_HEIGHT_MM = 77.0

REGIME_NAMES = {Regime.STICK_SLIP: "stick-slip", Regime.STEADY: "steady",
                Regime.NEVER_SLIPS: "never-slips"}


#: Significant digits of the written values: 1e-10 relative, far below any
#: noise, so ``--noise 0`` writes the forward values to that precision.
DIGITS = 10


# ---------------------------------------------------------------------------
# reading and checking a design
# ---------------------------------------------------------------------------


def read_design(path) -> pd.DataFrame:
    """Read a design CSV as text cells, indexed by the file's row number.

    The shared reader (:func:`.reading.read_table` with ``kind="design"``):
    the header is row 1 (comment and blank lines are skipped but counted),
    BOM, CRLF, ``;`` with decimal commas and Windows-1252 are read as for a
    measurement file. Cells are kept as text (copied into the output; a
    decimal comma becomes a point); :func:`simulate` converts the ones it
    needs under the same cell rules as the loader. Every column is kept (a
    design may carry labels), but a name close to a known one is an error. A
    column in another unit is read by the same rules as a measurement's
    (``height_m`` is ``height_mm`` × 1000, :data:`.reading.UNIT_FACTORS`): it is
    kept under the column's own name and unit, and so written to the output.
    ``frame.attrs`` holds ``file`` (the path, for error messages), ``units``
    (``{column: unit the header wrote}``, for their values as written) and
    ``notes`` (how the file was read).

    Raises
    ------
    InputError
        Missing or unreadable file, empty file, no data row, duplicated,
        empty or misspelt header, an unreadable delimiter, or a row whose
        number of fields differs from the header's.
    """
    table = read_table(path, kind="design")
    frame = table.frame
    frame.attrs.update(file=str(table.path), units=dict(table.units), notes=list(table.notes))
    return frame


def _where(design, position):
    """File and row of the ``position``-th design row, for error messages."""
    file = design.attrs.get("file")
    row = int(design.index[position]) if file is not None else position + 2
    return file, row


def _numbers(design, name, *, default=None, rule=None):
    """Column ``name`` of the design as floats, every cell checked.

    Cells obey the loader's rules (:data:`.reading.CELL_RULES`: sign, range
    and plausible units) and must be finite. ``rule`` is kept for the
    callers' reading; the rules come from the column's name. A missing
    column gives ``default`` broadcast to the rows, or an error when
    ``default`` is None.
    """
    del rule  # the column's name decides its rules (one table for every reader)
    n = len(design)
    file = design.attrs.get("file")
    if name not in design.columns:
        if default is None:
            raise InputError("missing design column", file=file, column=name)
        return np.full(n, float(default))
    rows = np.asarray(design.index if file is not None else np.arange(2, n + 2))
    values = parse_numbers(file, name, design[name].astype(str), rows)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        cell = str(design[name].iloc[bad[0]]).strip()
        what = "empty cell" if not cell else f"not a finite number: {cell!r}"
        raise InputError(what, file=file, row=int(rows[bad[0]]), column=name)
    check_cells(file, name, values, rows, unit=design.attrs.get("units", {}).get(name))
    return values


def _require(params, names, scene, reason=""):
    missing = [n for n in names if n not in params]
    if missing:
        why = f" ({reason})" if reason else ""
        raise UsageError(f"scene {scene} needs --set {', '.join(f'{n}=...' for n in missing)}"
                         f"{why}")


def _check_positive_mu(design, mu, what):
    bad = np.flatnonzero(~(mu > 0))
    if bad.size:
        file, row = _where(design, int(bad[0]))
        raise InputError(f"{what} = {mu[bad[0]]:.4g} is not positive with these parameters",
                         file=file, row=row)


# ---------------------------------------------------------------------------
# the scenes: forward values of the observed columns
# ---------------------------------------------------------------------------


def _friction_law(design, params, scene, *, mu_ref, b, c_rh, constants):
    """µ(V, RH) of the column or slider law, requiring the slopes the design needs."""
    _require(params, [mu_ref], scene)
    has_v = "velocity_um_s" in design.columns
    has_rh = "rh_pct" in design.columns
    _require(params, [b] if has_v else [], scene, "the design has velocity_um_s")
    _require(params, [c_rh] if has_rh else [], scene, "the design has rh_pct")
    velocity = _numbers(design, "velocity_um_s", default=constants.v_ref_um_s, rule="positive")
    rh = _numbers(design, "rh_pct", default=constants.rh_ref_pct, rule="rh")
    return mu_dynamic(velocity, rh, mu_ref=params[mu_ref], b=params.get(b, 0.0),
                      c_rh=params.get(c_rh, 0.0), constants=constants)


def _column(design, params, constants):
    _require(params, ["K"], "column")
    height_m = _numbers(design, "height_mm", rule="positive") * 1e-3
    direction = _numbers(design, "direction", default=1, rule="direction")
    mu = _friction_law(design, params, "column", mu_ref="mu_d_ref", b="b", c_rh="c_rh",
                       constants=constants)
    _check_positive_mu(design, mu, "mu_d")
    return {"force_N": _janssen_forces(design, height_m, params["K"] * mu, direction,
                                       constants)}


def _janssen_forces(design, height_m, p, direction, constants):
    """Eq. (1) on the design's rows; a force beyond the largest float is refused.

    Pushed up (ε = +1) a column's force grows as ``e^x``, ``x = 2pH/R``: past
    ``x ≈ 709`` (H/R ≈ 2500 at p = 0.14) it exceeds 1e308 N, which would be written
    as an empty cell. Such a column jams rather than slides: the row is an error.
    """
    with np.errstate(over="ignore"):
        force = janssen_force(height_m, p=p, direction=direction, constants=constants)
    bad = np.flatnonzero(~np.isfinite(force))
    if bad.size:
        file, row = _where(design, int(bad[0]))
        x = np.broadcast_to(janssen_argument(height_m, p=p, constants=constants), force.shape)
        raise InputError(f"the Janssen force overflows: x = 2·K·µ·H/R = {x[bad[0]]:.4g} "
                         "pushed up (direction +1) gives F = W·exprel(x) > 1e308 N; a column "
                         "this tall jams (use direction -1, or a shorter column)",
                         file=file, row=row)
    return force


def _slider(design, params, constants):
    _numbers(design, "velocity_um_s", rule="positive")  # required in this scene
    mu = _friction_law(design, params, "slider", mu_ref="mu_ref_slider", b="b_slider",
                       c_rh="c_rh_slider", constants=constants)
    _check_positive_mu(design, mu, "mu_slider")
    return {"mu": mu}


def _force_min_level(design, params, velocity, constants):
    """The true ``F_min`` of each row [N], and whether it is the fitted model's level.

    ``--set f_min`` (with ``f_min_slope``): the level ``f_min + f_min_slope·log10(V/V_ref)``
    of :mod:`janssen.models.scene_stickslip`, whose observation ``force_min_N`` the
    simulation writes on the rows that slip. A design column ``force_min_N``
    instead: each row's exact F_min, copied verbatim (F_min as a controlled
    variable, as before the fitted level).
    """
    if "force_min_N" in design.columns:
        if "f_min" in params:
            raise UsageError("the design gives force_min_N and --set f_min: give one (the "
                             "level's observation is written as force_min_N)")
        return _numbers(design, "force_min_N", rule="positive"), False
    _require(params, ["f_min"], "stickslip", "the design has no force_min_N")
    level = force_min_level(velocity, f_min=params["f_min"],
                            f_min_slope=params.get("f_min_slope", 0.0), constants=constants)
    _check_positive_mu(design, level, "the F_min level")
    return level, True


def _stickslip(design, params, constants, log_strength_scatter=None):
    """A column that sticks and slips: ``t_stick`` the root of ``S(t) e^ε − F_min − kVt``
    (eqs. 2–3), ``ε`` the rows' ``log_strength_scatter`` (0 when None); a row whose
    strength never catches its load is steady."""
    _require(params, ["K", "mu_s0", "beta_s"], "stickslip")
    if "c_rh" in params:
        raise UsageError("the stickslip scene's humidity slope of mu_s0 is c_rh_s (the "
                         "model's name; c_rh is the dynamic law's): use --set c_rh_s=...")
    if params["beta_s"] < 0:
        raise UsageError(f"beta_s must be non-negative (aging strengthens), got {params['beta_s']}")
    velocity = _numbers(design, "velocity_um_s", rule="positive")
    force_min, fitted_level = _force_min_level(design, params, velocity, constants)
    height_m = _numbers(design, "height_mm", default=STICK_HEIGHT_MM, rule="positive") * 1e-3
    mu_s0 = np.full(len(design), params["mu_s0"])
    beta_s = np.full(len(design), params["beta_s"])
    if "rh_pct" in design.columns:
        rh = _numbers(design, "rh_pct", rule="rh")  # checked and copied even if not used
        mu_s0 = humidity_law(rh, value=mu_s0, c_rh=params.get("c_rh_s", 0.0),
                             constants=constants)
        beta_s = humidity_law(rh, value=beta_s, c_rh=params.get("c_rh_beta_s", 0.0),
                              constants=constants)
    _check_positive_mu(design, mu_s0, "mu_s0")
    bad = np.flatnonzero(beta_s < 0)
    if bad.size:
        file, row = _where(design, int(bad[0]))
        raise InputError(f"beta_s = {beta_s[bad[0]]:.4g} at this humidity is negative "
                         "(aging strengthens) with these parameters", file=file, row=row)
    K = params["K"]
    # S(t) e^ε = F_min + kVt has the roots of S(t) = e^(−ε) F_min + k (e^(−ε) V) t: the
    # scattered strength is the solver's column law with the load scaled by e^(−ε)
    shrink = np.exp(-log_strength_scatter) if log_strength_scatter is not None else 1.0
    sol = solve_stick_time(velocity_um_s=velocity * shrink, force_min_N=force_min * shrink,
                           height_m=height_m, p_s0=K * mu_s0, q_s=K * beta_s,
                           constants=constants)
    force_max = force_min + constants.stiffness_N_m * velocity * 1e-6 * sol.t_stick_s
    regime = np.array([REGIME_NAMES[Regime(r)] for r in sol.regime], dtype=object)
    observed = {"force_max_N": force_max, "t_stick_s": sol.t_stick_s, "regime": regime}
    if fitted_level:  # the level's observation, on the rows that slip (DESIGN.md §3)
        observed = {"force_min_N": np.where(sol.regime == Regime.STICK_SLIP, force_min,
                                            np.nan), **observed}
    return observed


def _slider_stickslip(design, params, constants, log_strength_scatter=None):
    """A slider on a spring: ``t_stick`` the root of ``F_N µs(t) e^ε − F_min − kVt`` (eqs.
    2–3 with the slider's strength), ``k`` and ``F_N`` from the design, ``ε`` the rows'
    ``log_strength_scatter`` (0 when None)."""
    _require(params, ["mu_s0_slider", "beta_s_slider"], "slider_stickslip")
    if params["beta_s_slider"] < 0:
        raise UsageError("beta_s_slider must be non-negative (aging strengthens), got "
                         f"{params['beta_s_slider']}")
    if not params["mu_s0_slider"] > 0:
        raise UsageError(f"mu_s0_slider must be positive, got {params['mu_s0_slider']}")
    velocity = _numbers(design, "velocity_um_s", rule="positive")
    force_min = _numbers(design, "force_min_N", rule="positive")
    stiffness = _numbers(design, "stiffness_N_m", rule="positive")
    normal_load = _numbers(design, "normal_load_N", rule="positive")
    if log_strength_scatter is not None:  # F_N scales the strength F_N µs(t) and nothing else
        normal_load = normal_load * np.exp(log_strength_scatter)
    sol = solve_slider_stick_time(velocity_um_s=velocity, force_min_N=force_min,
                                  stiffness_N_m=stiffness, normal_load_N=normal_load,
                                  mu_s0=params["mu_s0_slider"],
                                  beta_s=params["beta_s_slider"])
    regime = np.array([REGIME_NAMES[Regime(r)] for r in sol.regime], dtype=object)
    return {"force_max_N": sol.force_max_N, "t_stick_s": sol.t_stick_s, "regime": regime}


def _ar1_series(z, rho):
    """A stationary AR(1) series of unit innovations ``z``: ``e_1 = z_1/√(1 − ρ²)``,
    ``e_i = ρ e_{i−1} + z_i`` (``ρ = 0``: ``z`` itself)."""
    if not (math.isfinite(rho) and -1 < rho < 1):
        raise UsageError(f"rho_slider_stickslip must be in (-1, 1), got {rho}")
    e = np.array(z, dtype=float)
    if rho == 0 or e.size == 0:
        return e
    e[0] /= math.sqrt(1.0 - rho * rho)
    for i in range(1, e.size):   # a recursion: scipy.signal.lfilter's import costs more
        e[i] += rho * e[i - 1]
    return e


def _static(design, params, constants):
    _require(params, ["mu_s_static"], "static")
    mu_s = params["mu_s_static"]
    if not mu_s > 0:
        raise UsageError(f"mu_s_static must be positive, got {mu_s}")
    if "height_mm" not in design.columns:  # tripod on a tilted plate: µs = tan θ
        return {"tilt_deg": np.full(len(design), math.degrees(math.atan(mu_s)))}
    _require(params, ["K"], "static", "a static Janssen design (it has height_mm)")
    height_m = _numbers(design, "height_mm", rule="positive") * 1e-3
    direction = _numbers(design, "direction", default=-1, rule="direction")
    return {"force_N": _janssen_forces(design, height_m, params["K"] * mu_s, direction,
                                       constants)}


def _wall_stress(design, params, constants):
    """``σ_rr = K·σ_zz(H − z)`` at each row's sensor, with the column's friction law."""
    _require(params, ["K"], "wall_stress")
    height_mm = _numbers(design, "height_mm", rule="positive")
    sensor_mm = _numbers(design, "sensor_height_mm")
    bad = np.flatnonzero(~(sensor_mm < height_mm))
    if bad.size:
        file, row = _where(design, int(bad[0]))
        raise InputError(f"sensor height {sensor_mm[bad[0]]:g} mm is not below the column "
                         f"height {height_mm[bad[0]]:g} mm", file=file, row=row,
                         column="sensor_height_mm")
    direction = _numbers(design, "direction", default=1, rule="direction")
    mu = _friction_law(design, params, "wall_stress", mu_ref="mu_d_ref", b="b", c_rh="c_rh",
                       constants=constants)
    _check_positive_mu(design, mu, "mu_d")
    with np.errstate(over="ignore"):
        stress = np.exp(log_wall_stress(height_mm * 1e-3, sensor_mm * 1e-3, K=params["K"],
                                        p=params["K"] * mu, direction=direction,
                                        constants=constants))
    bad = np.flatnonzero(~np.isfinite(stress))
    if bad.size:
        file, row = _where(design, int(bad[0]))
        raise InputError("the wall stress overflows (> 1e308 Pa): a column this tall pushed "
                         "up jams (use direction -1, or a shorter column)", file=file, row=row)
    return {"wall_stress_Pa": stress}


_FORWARD = {"column": _column, "slider": _slider, "stickslip": _stickslip,
            "slider_stickslip": _slider_stickslip, "static": _static,
            "wall_stress": _wall_stress}

# How each observed column is noised: "log" multiplicative log-normal, "abs"
# additive normal with sd REL·value; absent: written noise-free.
_NOISE = {"force_N": "log", "wall_stress_Pa": "log", "force_max_N": "log",
          "force_min_N": "abs", "mu": "abs", "tilt_deg": "abs"}


def _add_noise(observed, noise_rel, seed, absolute_sd=None):
    """Noise every noisy column of ``observed`` in place; columns draw in a fixed order.

    ``absolute_sd``: ``{column: sd}`` of columns noised with that absolute sd
    instead of ``REL·value`` (the F_min level's ``sigma_f_min`` [N]).
    """
    rng = np.random.default_rng(seed)
    absolute_sd = absolute_sd or {}
    for name, values in observed.items():
        kind = _NOISE.get(name)
        if kind is None:
            continue
        z = rng.standard_normal(len(values))
        if name in absolute_sd:
            observed[name] = values + absolute_sd[name] * z
        elif kind == "log":
            observed[name] = values * np.exp(noise_rel * z)
        else:
            observed[name] = values + noise_rel * np.abs(values) * z


def simulate(scene, design: pd.DataFrame, *, params: dict, noise_rel=0.0, seed=0,
             constants: Constants = PAPER) -> pd.DataFrame:
    """Add a scene's observed columns to a design, from the forward models.

    Parameters
    ----------
    scene : {"column", "slider", "stickslip", "slider_stickslip", "static", "wall_stress"}
        Kind of experiment (see the module docstring for the columns).
    design : DataFrame
        Controlled variables, one row per measurement; numbers or numeric
        text (as :func:`read_design` returns). Its columns are copied
        unchanged into the result.
    params : dict
        Parameter name → value (DESIGN.md §6 names: ``K``, ``mu_d_ref``,
        ``b``, ``c_rh``, ``mu_s0``, ``beta_s``, ``mu_ref_slider``,
        ``b_slider``, ``c_rh_slider``, ``mu_s_static``, ``mu_s0_slider``,
        ``beta_s_slider``). Parameters the scene
        does not use are ignored.
    noise_rel : float
        Relative noise level REL ≥ 0; 0 gives the exact forward values.
    seed : int
        Seed of ``numpy.random.default_rng``.
    constants : Constants
        Geometry and material constants.

    Returns
    -------
    DataFrame
        The design's columns followed by the observed ones (floats; NaN for
        the ``force_max_N`` and ``t_stick_s`` of rows without stick-slip).

    Raises
    ------
    InputError
        Unknown scene or parameter, a missing parameter, a design column
        missing or holding a bad value (file, row and column named), a
        design that already holds an output column.
    """
    if scene not in SIMULATED_SCENES:
        raise UsageError(f"unknown scene {scene!r}; valid scenes: {', '.join(SIMULATED_SCENES)}")
    unknown = sorted(set(params) - set(PARAMETERS))
    if unknown:
        raise UsageError(f"unknown parameter {', '.join(unknown)}; valid: {', '.join(PARAMETERS)}")
    if not (isinstance(noise_rel, (int, float)) and math.isfinite(noise_rel) and noise_rel >= 0):
        raise UsageError(f"--noise must be a finite number >= 0, got {noise_rel}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {seed}")
    if len(design) == 0:
        raise InputError("the design has no rows", file=design.attrs.get("file"))
    for name in OUTPUT_COLUMNS[scene]:
        if name in design.columns:
            raise InputError(f"the design already has {name!r}, an output of the {scene} scene",
                             file=design.attrs.get("file"), column=name)

    rng = np.random.default_rng(int(seed))
    if scene in ("stickslip", "slider_stickslip"):
        # their noise is the strength's, drawn before the root is solved (module docstring);
        # the slider's rows are AR(1) in row order with rho_slider_stickslip
        scatter = float(noise_rel) * _ar1_series(
            rng.standard_normal(len(design)), params.get("rho_slider_stickslip", 0.0)) \
            if noise_rel > 0 else None
        observed = _FORWARD[scene](design, params, constants, log_strength_scatter=scatter)
    else:
        observed = _FORWARD[scene](design, params, constants)
    absolute = {"force_min_N": params["sigma_f_min"]} if (
        "force_min_N" in observed and "sigma_f_min" in params) else {}
    if absolute and not params["sigma_f_min"] >= 0:
        raise UsageError(f"sigma_f_min must be >= 0, got {params['sigma_f_min']}")
    if scene == "stickslip" and "force_min_N" in observed and (noise_rel > 0
                                                               or any(absolute.values())):
        # the F_min level's observation, from the same stream after the scatter
        level = observed["force_min_N"]
        sd = absolute.get("force_min_N", float(noise_rel) * np.abs(level))
        observed["force_min_N"] = level + sd * rng.standard_normal(len(level))
        # the stick time read off the written forces (the root itself with sigma_f_min 0)
        load_rate = constants.stiffness_N_m * _numbers(design, "velocity_um_s") * 1e-6
        observed["t_stick_s"] = (observed["force_max_N"] - observed["force_min_N"]) / load_rate
    elif scene not in ("stickslip", "slider_stickslip") and (noise_rel > 0
                                                             or any(absolute.values())):
        _add_noise(observed, float(noise_rel), int(seed), absolute)
    result = design.reset_index(drop=True)
    for name, values in observed.items():
        result[name] = values
    result.attrs = {}
    return result


# ---------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------


def parse_simulation_settings(settings) -> tuple[dict, dict]:
    """Split ``--set`` options into simulation parameters and constants
    (:func:`.settings.split_settings` with :data:`PARAMETERS`)."""
    params, constant_values = split_settings(settings, (*PARAMETERS, *SETTABLE_PRODUCTS))
    return resolve_products(params, SETTABLE_PRODUCTS), constant_values


def _format(values) -> list:
    """Cells of an output column: floats to :data:`DIGITS` digits, NaN as empty."""
    if values.dtype == object:
        return ["" if v is None else str(v) for v in values]
    return ["" if not np.isfinite(v) else f"{v:.{DIGITS}g}" for v in values]


def write_simulation(scene, design_path, output, *, settings=(), noise=0.0, seed=0,
                     pool=()) -> str:
    """Simulate ``scene`` on a design and write OUT.csv (``janssen simulate``).

    Writes the design's cells verbatim followed by the observed columns; the
    output appears only when complete (nothing is written on an error). A
    one-line summary is returned (the command prints it to stderr).

    Parameters
    ----------
    scene : str
        One of :data:`SIMULATED_SCENES`.
    design_path, output : str or Path
        The design CSV and the file to write.
    settings : iterable of str
        ``NAME=VALUE`` texts: parameters and constants (``--set``).
    noise : float
        Relative noise level (``--noise``).
    seed : int
        Seed of the noise.
    pool : iterable of str
        ``NAME=SD`` texts (``--pool``): one value of ``NAME`` per value of the design's
        ``run`` column, drawn about its ``--set`` value (:mod:`.pooling.simulate`).

    Returns
    -------
    str
        The summary line.
    """
    # the run-by-run simulation (pandas-bearing, as this module)
    from .pooling.simulate import parse_pool_settings, simulate_runs

    if scene not in SIMULATED_SCENES:
        raise UsageError(f"unknown scene {scene!r}; "
                         f"valid scenes: {', '.join(SIMULATED_SCENES)}")
    params, constant_values = parse_simulation_settings(settings)
    try:
        constants = PAPER.with_values(**constant_values)
    except ValueError as err:
        raise UsageError(str(err)) from None
    design = read_design(design_path)
    pooled = parse_pool_settings(pool)
    if pooled:
        result, levels = simulate_runs(simulate, scene, design, params=params, pool=pooled,
                                       noise_rel=noise, seed=seed, constants=constants)
    else:
        result = simulate(scene, design, params=params, noise_rel=noise, seed=seed,
                          constants=constants)

    table = design.reset_index(drop=True).copy()
    table.attrs = {}
    for name in result.columns[len(design.columns):]:
        table[name] = _format(result[name].to_numpy())
    with atomic_file(output) as tmp:
        table.to_csv(tmp, index=False, lineterminator="\n")

    unused = sorted(set(params) - _used_parameters(scene, design, params))
    note = "".join(f"; {text}" for text in design.attrs.get("notes", ()))
    note += f"; unused parameters: {', '.join(unused)}" if unused else ""
    if pooled:
        note += "; runs: " + ", ".join(
            f"{run} " + " ".join(f"{n}={v:.6g}" for n, v in drawn.items())
            for run, drawn in levels.items())
    if scene in ("stickslip", "slider_stickslip"):
        start = result["force_min_N"].to_numpy(float) if "force_min_N" in result else \
            _numbers(design, "force_min_N")
        inverted = int(np.sum(result["force_max_N"].to_numpy() <= start))
        if inverted:
            note += f"; warning: {inverted} rows with force_max_N <= force_min_N (noise)"
    return (f"janssen simulate: {scene}, {len(table)} rows -> {output} "
            f"(noise {noise:g}, seed {seed}){note}")


def _used_parameters(scene, design, params) -> set:
    """Names of the parameters the scene read for this design (for the summary line)."""
    cols = set(design.columns)
    if scene in ("column", "wall_stress"):
        return {"K", "mu_d_ref"} | ({"b"} if "velocity_um_s" in cols else set()) | (
            {"c_rh"} if "rh_pct" in cols else set())
    if scene == "slider":
        return {"mu_ref_slider", "b_slider"} | ({"c_rh_slider"} if "rh_pct" in cols else set())
    if scene == "slider_stickslip":
        return {"mu_s0_slider", "beta_s_slider"}
    if scene == "stickslip":
        level = set() if "force_min_N" in cols else {"f_min", "f_min_slope", "sigma_f_min"}
        return {"K", "mu_s0", "beta_s"} | level | (
            {"c_rh_s", "c_rh_beta_s"} if "rh_pct" in cols else set())
    return {"mu_s_static"} | ({"K"} if "height_mm" in cols else set())
