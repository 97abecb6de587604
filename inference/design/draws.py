"""The prior of the next experiment: today's posterior draws, completed from the priors.

A *block* is one model's draws (``{name: array of M draws}``, fixed values as floats)
with what a candidate needs to read them: the column law it was fitted under
(``own``, or one of the gap's laws) and the conditions each level refers to. A
parameter target has one block (the fit of FILE...); the gap target has one per law
(shared, K_moves, mu_differs), each weighted by today's model weight.

A candidate may need a parameter the fit does not hold (a slider's ``b_slider`` after
a stick-slip fit, ``beta_s`` after a column fit): it is drawn from its prior
(:data:`janssen.models.priors.DEFAULT_PRIORS`, the K rule of
:func:`~janssen.models.priors.k_prior_defaults`), independently of the fitted ones,
and the design output lists it. A level whose slope was not fitted (a column at one
velocity has no ``b``) refers to the data's conditions, not to ``V_ref`` / ``RH_ref``
(:func:`reference_conditions`): the prior slope then moves it away from where it was
measured, not away from a reference the data never saw.

The wall normal-stress sensor's noise ``sigma_wall_stress`` comes from the fit's draws
when a fitted wall-stress file holds it; otherwise it is the documented
:data:`WALL_STRESS_REL_SD` (a relative sd of 3 % on σ_rr, a strain-gauge membrane's
calibration scatter; state another with ``fixed``).
"""

import zlib
from dataclasses import dataclass, field

import numpy as np
from janssen.models.priors import DEFAULT_PRIORS, k_prior_defaults
from scipy import stats

__all__ = ["Block", "WALL_STRESS_REL_SD", "prior_draws", "complete_block",
           "reference_conditions", "block_from_fit"]

#: Relative sd of a wall normal-stress reading (on log σ_rr) when no file holds it.
WALL_STRESS_REL_SD = 0.03


@dataclass
class Block:
    """One model's draws, as the candidates read them.

    Attributes
    ----------
    values : dict
        ``{name: ndarray (M,)}`` of draws; a fixed parameter as a float.
    law : str
        Column law of the model (``own``, ``shared``, ``K_moves``, ``mu_differs``).
    reference : dict
        ``{scene: {"velocity_um_s": V, "rh_pct": RH}}``: where that scene's levels
        refer to (:func:`reference_conditions`).
    anchor_decades : float
        ``log10(V_anchor/V_ref)`` of K_moves' K(V) (0 otherwise).
    from_prior : list of str
        Names drawn from their priors (not held by the fit).
    data_conditions : dict
        ``{scene: {column: [min, max]}}`` of the fitted rows, and ``rh_pct_median``
        (for the default menu).
    """

    values: dict
    law: str = "own"
    reference: dict = field(default_factory=dict)
    anchor_decades: float = 0.0
    from_prior: list = field(default_factory=list)
    data_conditions: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        """Number of draws M."""
        return next(len(v) for v in self.values.values() if np.ndim(v) == 1)


def prior_draws(prior, size, rng) -> np.ndarray:
    """``size`` draws of a :class:`~janssen.models.priors.Prior` (SciPy's distributions,
    parameterised as PyMC's: ``LogNormal(mu, sigma)`` of the log, ``Gamma(alpha, beta)``
    with rate ``beta``, ``Exponential(lam)`` with rate ``lam``)."""
    a = prior.args
    dist = {
        "Normal": lambda: stats.norm(a["mu"], a["sigma"]),
        "StudentT": lambda: stats.t(a["nu"], a["mu"], a["sigma"]),
        "HalfNormal": lambda: stats.halfnorm(0.0, a["sigma"]),
        "HalfCauchy": lambda: stats.halfcauchy(0.0, a["beta"]),
        "LogNormal": lambda: stats.lognorm(a["sigma"], scale=np.exp(a["mu"])),
        "Gamma": lambda: stats.gamma(a["alpha"], scale=1.0 / a["beta"]),
        "Exponential": lambda: stats.expon(scale=1.0 / a["lam"]),
        "Uniform": lambda: stats.uniform(a["lower"], a["upper"] - a["lower"]),
        "TruncatedNormal": lambda: stats.truncnorm(
            (a.get("lower", -np.inf) - a["mu"]) / a["sigma"],
            (a.get("upper", np.inf) - a["mu"]) / a["sigma"], a["mu"], a["sigma"]),
    }[prior.dist]()
    return dist.rvs(size=size, random_state=rng)


def complete_block(block: Block, names, *, kinds=(), priors=None, seed=0) -> Block:
    """``block`` with every name of ``names`` it lacks drawn from its prior.

    ``kinds``: the fitted files' kinds (the K prior rule); ``priors``: the user's
    overrides. ``sigma_wall_stress``, if the fit lacks it, is :data:`WALL_STRESS_REL_SD`
    (module docstring).
    Each name draws from its own stream (``seed`` and the name), so that blocks of
    one size (the gap's laws) get the same draws of it: a parameter no law holds then
    tells the laws apart by nothing, not by the chance of independent draws.
    """
    table = {**DEFAULT_PRIORS, **k_prior_defaults(kinds), **dict(priors or {})}
    values, drawn = dict(block.values), list(block.from_prior)
    for name in names:
        if name in values:
            continue
        if name == "sigma_wall_stress":
            values[name] = WALL_STRESS_REL_SD
            continue
        rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
        values[name] = prior_draws(table[name], block.size, rng)
        drawn.append(name)
    return Block(values=values, law=block.law, reference=block.reference,
                 anchor_decades=block.anchor_decades, from_prior=drawn,
                 data_conditions=block.data_conditions)


#: Slope parameters of each scene's levels: (velocity slope, humidity slope).
_SLOPES = {"column": (("b", "b_slider", "b_col", "kappa"), ("c_rh", "c_rh_slider")),
           "slider": (("b_slider",), ("c_rh_slider",)),
           "stickslip": (("beta_s",), ("c_rh_s",))}


def reference_conditions(values, frames, constants) -> dict:
    """``{scene: {"velocity_um_s", "rh_pct"}}``: the conditions each scene's levels refer to.

    ``V_ref`` / ``RH_ref`` where the fit holds the slope that carries the level there
    (the model's convention), else the fitted rows' own (geometric-mean velocity,
    median RH): a column fitted at 16 µm/s without ``b`` has its ``mu_d_ref`` at
    16 µm/s. A scene without data refers to ``V_ref`` / ``RH_ref`` (its levels are
    then prior draws anyway). The stick-slip velocity is not a level's condition
    (``µs0`` is µs at 1 s), only its humidity is.
    """
    out = {}
    for scene, (v_slopes, rh_slopes) in _SLOPES.items():
        frame = frames.get(scene)
        ref = {"velocity_um_s": constants.v_ref_um_s, "rh_pct": constants.rh_ref_pct}
        if frame is not None:
            if scene != "stickslip" and not any(n in values for n in v_slopes) \
                    and "velocity_um_s" in frame:
                ref["velocity_um_s"] = float(10 ** np.mean(np.log10(
                    frame["velocity_um_s"].dropna().to_numpy(float))))
            if not any(n in values for n in rh_slopes) and "rh_pct" in frame:
                ref["rh_pct"] = float(np.median(frame["rh_pct"].dropna().to_numpy(float)))
        out[scene] = ref
    return out


def _conditions(frames) -> dict:
    out = {}
    for kind, frame in frames.items():
        out[kind] = {c: [float(frame[c].min()), float(frame[c].max())]
                     for c in ("velocity_um_s", "rh_pct", "height_mm") if c in frame
                     and frame[c].notna().any()}
        if "rh_pct" in out[kind]:
            out[kind]["rh_pct_median"] = float(frame["rh_pct"].median())
    return out


def block_from_fit(spec, tree, datasets, *, law="own", anchor_decades=0.0) -> Block:
    """The :class:`Block` of a fitted model (``spec``, ``tree`` of a :class:`FitResult`)."""
    # fitting imports PyMC lazily; these two are NumPy/pandas only
    from janssen.models.model_builder import frames_by_kind

    from ..fitting import posterior_values

    values = posterior_values(spec, tree)
    frames = frames_by_kind(datasets)
    return Block(values=values, law=law,
                 reference=reference_conditions(values, frames, spec.constants),
                 anchor_decades=anchor_decades, data_conditions=_conditions(frames))
