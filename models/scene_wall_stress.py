"""The wall-stress scene: a wall normal-stress sensor in a moving column (DESIGN.md §7).

A sensor at height ``z`` above the piston of a column of height ``H`` reads the
normal stress the beads press on the wall there, ``σ_rr = K·σ_zz(H − z)``, with
``σ_zz(h) = ρ g h·exprel(ε·2ph/R)`` the vertical stress of Janssen's slice
balance at depth ``h`` (:func:`.janssen.log_wall_stress`). The column's force sees
``K`` and ``µ`` only through ``p = K·µ``; the wall stress sees ``p`` in its depth
profile and ``K`` in its level, so a column file with a wall-stress file (or a
wall-stress file alone, over several sensor heights) holds ``K`` and ``µd_ref``
apart.

The scene shares the column's friction law and its ``K``: the rows of both kinds
are one law ``p(V, RH) = K(V)·µd(V, RH)`` (:func:`janssen.models.scenes.build_model`),
``K(V) = K_dyn·(V/V_a)^κ`` under the gap's ``K_moves``. Its own parameter is the
relative noise ``sigma_wall_stress`` (unless the file gives ``wall_stress_sd_Pa``).

Likelihood: ``log σ_rr ~ Normal(log σ_rr(H, z; K(V), p(V, RH), ε), σ)``, σ the
per-row ``wall_stress_sd_Pa / wall_stress_Pa`` when given, else
``sigma_wall_stress`` (multiplicative noise, as on the column's forces).
"""

import numpy as np

from .constants import Constants
from .friction import humidity_offset, velocity_decades
from .janssen import invert_janssen, log_wall_stress
from .model_builder import least_squares, varies

__all__ = ["wall_stress_held", "wall_stress_initial", "wall_stress_likelihood",
           "WALL_P_GRID"]

#: Products ``p = K·µ`` the start of a wall-stress file alone is searched over: a
#: friction coefficient of 0.005–1.5 times K ≈ 1, the range of any steel-on-metal
#: wall; the profile's curvature picks one, its level then K.
WALL_P_GRID = np.linspace(0.005, 1.5, 300)


def wall_stress_held(frame) -> list[str]:
    """The scene's own parameters: its noise, unless each row states its sd."""
    return [] if "wall_stress_sd_Pa" in frame else ["sigma_wall_stress"]


def _depths(frame):
    return (frame["height_mm"].to_numpy(float) - frame["sensor_height_mm"].to_numpy(float)) \
        * 1e-3


def _offsets(frame, c):
    """``(log10(V/V_ref), RH − RH_ref)`` of each row; 0 where a column is absent."""
    n = len(frame)
    v = frame["velocity_um_s"].fillna(c.v_ref_um_s).to_numpy() if "velocity_um_s" in frame \
        else np.full(n, c.v_ref_um_s)
    rh = frame["rh_pct"].fillna(c.rh_ref_pct).to_numpy() if "rh_pct" in frame \
        else np.full(n, c.rh_ref_pct)
    return velocity_decades(v, constants=c), humidity_offset(rh, constants=c)


def wall_stress_initial(frame, c: Constants, init: dict) -> dict:
    """Data-driven starts of ``K`` (and ``K_dyn``), and of the law ``p, q_b, q_rh`` when
    no column file gave them (``init``: the starts found so far).

    With the column's law start ``p(V, RH)``, ``log K`` is the median of
    ``log σ_rr − log σ_zz(h; p)`` over the rows. Without it, ``p`` is the constant of
    :data:`WALL_P_GRID` whose profile leaves the least scatter in that difference
    (the depth profile's curvature), ``K`` that difference's mean; each row is then
    inverted for its own ``p`` (``πR²·σ_rr/K`` is the Janssen force of a column of
    height ``h``, eq. (1)) and the law fitted to those by least squares.
    """
    depth = _depths(frame)
    log_stress = np.log(frame["wall_stress_Pa"].to_numpy(float))
    direction = frame["direction"].to_numpy(float)
    decades, d_rh = _offsets(frame, c)
    out = {}
    if "p" in init:
        p = init["p"] + init.get("q_b", 0.0) * decades + init.get("q_rh", 0.0) * d_rh
        p = np.maximum(p, 1e-6)
        residual = log_stress - log_wall_stress(depth, 0.0, K=1.0, p=p, direction=direction,
                                                constants=c)
        k = float(np.exp(np.nanmedian(residual)))
    else:
        residual = log_stress[None, :] - log_wall_stress(
            depth[None, :], 0.0, K=1.0, p=WALL_P_GRID[:, None], direction=direction[None, :],
            constants=c)
        best = int(np.argmin(np.var(residual, axis=1)))
        k = float(np.exp(residual[best].mean()))
        p_rows = invert_janssen(np.exp(log_stress) / k * np.pi * c.radius_m ** 2, depth,
                                direction=direction, constants=c)
        columns, keys = [np.ones(len(frame))], ["p"]
        for name, column, key in (("velocity_um_s", decades, "q_b"), ("rh_pct", d_rh, "q_rh")):
            if varies(frame, name):
                columns.append(column)
                keys.append(key)
        coef = least_squares(p_rows, columns)
        out.update({"p": float(WALL_P_GRID[best])} if coef is None
                   else dict(zip(keys, map(float, coef), strict=True)))
    out.update(K=k, K_dyn=k)
    return out


def wall_stress_likelihood(builder, frame, *, K, p, constants: Constants):
    """``log σ_rr ~ Normal(log K(V)·σ_zz(H − z; p(V, RH)), σ)`` of the rows of ``frame``.

    Parameters
    ----------
    builder : Builder
        The model's :class:`~.model_builder.Builder` (inside an active ``pm.Model``).
    frame : pandas.DataFrame
        The wall-stress rows (``height_mm``, ``sensor_height_mm``, ``direction``,
        ``wall_stress_Pa``, optional ``wall_stress_sd_Pa``).
    K, p : TensorVariable or float
        ``K(V)`` and ``p(V, RH) = K(V)·µd(V, RH)`` of each row (or one value for all).
    constants : Constants
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm

    # The rows' geometry as data (Builder.covariate): one compiled graph per file shape.
    height = builder.covariate("wall_stress_height_m", frame["height_mm"].to_numpy() * 1e-3)
    sensor = builder.covariate("wall_stress_sensor_height_m",
                               frame["sensor_height_mm"].to_numpy() * 1e-3)
    direction = builder.covariate("wall_stress_direction", frame["direction"].to_numpy(float))
    mu = log_wall_stress(height, sensor, K=K, p=p, direction=direction, constants=constants)
    stress = frame["wall_stress_Pa"].to_numpy(float)
    sigma = builder.covariate("wall_stress_rel_sd",
                              frame["wall_stress_sd_Pa"].to_numpy() / stress) \
        if "wall_stress_sd_Pa" in frame else builder.plain("sigma_wall_stress")
    pm.Normal("obs_wall_stress", mu=mu, sigma=sigma,
              observed=builder.observation("obs_wall_stress", np.log(stress)))
