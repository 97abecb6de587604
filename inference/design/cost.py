"""Lab hours of a candidate measurement: a set-up time plus the time of its rows.

``cost_h = SETUP_H[scene] + repeats × row_hours``, with ``row_hours``:

- stick-slip: the predicted stick time of one cycle at that V (the stick-time solver at
  today's posterior median, :func:`~janssen.models.stick.solve_stick_time`); a cycle
  predicted steady costs a steady row's time;
- a driven steady measurement (column force, slider friction, wall stress): the time
  to drive the piston or slider over :data:`STEADY_TRAVEL_MM` at V (the travel over
  which a steady force is averaged) plus :data:`ROW_OVERHEAD_H`;
- static Janssen (a filling and a measurement) and tripod (one tilt):
  :data:`STATIC_ROW_H`.

The numbers are stated guesses of a lab's routine, not measured; a menu row's
``cost_h`` overrides the model for that row. At 5 nm/s one stick-slip cycle of the
bundled column lasts ≈ 6 h and a steady row ≈ 11 h; at 100 µm/s a slider row is
minutes.
"""

import numpy as np
from janssen.models.stick import solve_stick_time

from .candidates import stick_inputs
from .draws import Block

__all__ = ["SETUP_H", "STEADY_TRAVEL_MM", "ROW_OVERHEAD_H", "STATIC_ROW_H", "cost_hours",
           "median_block"]

#: Set-up time of a run of each scene [h] (filling, mounting, calibration).
SETUP_H = {"column": 1.0, "slider": 0.25, "wall_stress": 2.0, "stickslip": 1.0,
           "static_janssen": 0.25, "tripod": 0.1}
#: Travel over which a steady force is averaged [mm].
STEADY_TRAVEL_MM = 0.2
#: Reading and bookkeeping of one row [h].
ROW_OVERHEAD_H = 0.05
#: One static Janssen filling and measurement, or one tripod tilt [h].
STATIC_ROW_H = {"static_janssen": 0.25, "tripod": 0.05}


def median_block(block):
    """``block`` with every draw array replaced by its median (one draw, M = 1)."""

    values = {k: (np.array([np.median(v)]) if np.ndim(v) == 1 else v)
              for k, v in block.values.items()}
    return Block(values=values, law=block.law, reference=block.reference,
                 anchor_decades=block.anchor_decades, from_prior=block.from_prior,
                 data_conditions=block.data_conditions)


def _steady_row_h(velocity_um_s) -> float:
    return STEADY_TRAVEL_MM * 1e3 / velocity_um_s / 3600.0 + ROW_OVERHEAD_H


def cost_hours(cand, median, constants) -> float:
    """Lab hours of candidate ``cand`` (module docstring); ``median``: a one-draw block
    (:func:`median_block`) with the parameters its scene needs."""
    if "cost_h" in cand:
        return float(cand["cost_h"])
    scene, repeats = cand["scene"], int(cand.get("repeats", 1))
    if scene in STATIC_ROW_H:
        return SETUP_H[scene] + repeats * STATIC_ROW_H[scene]
    velocity = cand.get("velocity_um_s", constants.v_ref_um_s)
    row = _steady_row_h(velocity)
    if scene == "stickslip":
        x = stick_inputs(cand, median, constants)
        sol = solve_stick_time(velocity_um_s=x["velocity_um_s"], force_min_N=x["force_min_N"],
                               height_m=x["height_m"], p_s0=x["p_s0"], q_s=x["q_s"],
                               constants=constants)
        t = float(sol.t_stick_s[0])
        if np.isfinite(t):
            row = t / 3600.0 + ROW_OVERHEAD_H
    return SETUP_H[scene] + repeats * row
