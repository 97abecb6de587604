"""Where V_ref may sit: each friction level at V_ref must stay clear of its bound 0.

``shared`` and ``mu_differs`` write the column's friction law, and every law
the slider's, as µ_ref + b·log10(V/V_ref) (DESIGN.md §2), with a positive
prior on the level µ_ref, the friction *at* V_ref. Moving V_ref only
re-expresses the same line while the line stays positive at V_ref; below the
velocity where the fitted line reaches 0 (the bundled slider's law near
4·10⁻⁴ µm/s) the positivity bound cuts the posterior, and the fits, the
comparison and the verdict then move with V_ref. ``K_moves`` carries the
column's level at its anchor, not at V_ref (its slider law does not).

:func:`check_reference` refuses such a V_ref after the base fits (the line's
zero is a property of the fitted laws, not of the files): a level whose
posterior mean lies fewer than :data:`LEVEL_CLEARANCE_SD` posterior sds above
0 is taken to touch its bound.
"""

import math

import numpy as np

from ..errors import UsageError
from .column import parameter_draws

__all__ = ["LEVEL_CLEARANCE_SD", "REFERENCE_LEVELS", "check_reference"]


#: A level whose posterior mean is fewer than this many posterior sds above its bound 0
#: touches it (a normal posterior 3 sd from a bound loses 0.13 % of its mass to it).
LEVEL_CLEARANCE_SD = 3.0


#: ``{law: ((level, slope, which law, observed variable), ...)}``: the levels at V_ref
#: each gap law holds under a positive prior, with the slope that carries them.
REFERENCE_LEVELS = {
    "shared": (("mu_d_ref", "b_slider", "column", "obs_column"),
               ("mu_ref_slider", "b_slider", "slider", "obs_slider")),
    "K_moves": (("mu_ref_slider", "b_slider", "slider", "obs_slider"),),
    "mu_differs": (("mu_d_ref", "b_col", "column", "obs_column"),
                   ("mu_ref_slider", "b_slider", "slider", "obs_slider")),
}


def check_reference(fits) -> None:
    """Refuse a V_ref at which a fitted friction level touches its bound 0.

    Parameters
    ----------
    fits : dict
        ``{law: FitResult}`` of the base fits.

    Raises
    ------
    UsageError
        Naming ``--set v_ref_um_s``, the level, its posterior, the velocity
        at which the fitted law reaches 0, and the velocities measured.
    """
    for law, levels in REFERENCE_LEVELS.items():
        fit = fits.get(law)
        if fit is None:
            continue
        post, fixed, c = fit.tree["posterior"], fit.spec.fixed, fit.spec.constants
        prior = fit.spec.priors
        for level, slope, which, observed in levels:
            if level not in post or level not in prior or not prior[level].positive:
                continue
            # a pooled level: its population median (.column.parameter_draws)
            mu = np.asarray(parameter_draws(post, fixed, level), float).ravel()
            mean, sd = float(mu.mean()), float(mu.std())
            if mean >= LEVEL_CLEARANCE_SD * sd:
                continue
            v = fit.spec.observed[observed]["velocity_um_s"].dropna().to_numpy(float)
            b = float(np.mean(parameter_draws(post, fixed, slope)))
            # The line's zero from its value at the slowest measured velocity, where the
            # data (not the bound) set it.
            at_slowest = mean + b * math.log10(v.min() / c.v_ref_um_s)
            zero = (f"; the fitted {which} law reaches 0 near "
                    f"{v.min() * 10 ** (-at_slowest / b):.2g} µm/s" if b > 0 else "")
            raise UsageError(
                f"--set v_ref_um_s={c.v_ref_um_s:g}: the {which} friction at V_ref "
                f"({level}, {law}) is {mean:.3g} ± {sd:.2g}, within {LEVEL_CLEARANCE_SD:g} sd "
                f"of its bound 0{zero}, so the positivity of the level would cut the "
                f"posterior; choose V_ref within the velocities measured "
                f"({v.min():g}–{v.max():g} µm/s)")
