"""Priors of the friction parameters: defaults, parsing and evaluation.

A prior is a small value object ``Prior(name, args)`` such as
``Prior("TruncatedNormal", {"mu": 1.08, "sigma": 0.05, "lower": 0.0})``. It
can be parsed from the command line (``--prior 'K=Normal(1.08, 0.1)'``),
turned into a PyMC distribution, drawn from (for simulation-based
calibration) and printed back. The defaults below are grounded in the
paper's published values (DESIGN.md §1) or in physics (friction
coefficients and the aging rate are positive).
"""

import math
import re
from dataclasses import dataclass, field

__all__ = ["Prior", "DEFAULT_PRIORS", "POSITIVE", "parse_prior", "prior_for", "RATIONALE",
           "K_WEAK_PRIOR", "K_PRIOR_NAMES", "k_prior_defaults",
           "k_prior_rule", "POP_SD_PRIORS", "POP_SD_RATIONALE", "pop_sd_prior"]

# Distribution name -> (positional argument names, whether support is positive).
_DISTRIBUTIONS = {
    "Normal": (("mu", "sigma"), False),
    "StudentT": (("nu", "mu", "sigma"), False),
    "TruncatedNormal": (("mu", "sigma", "lower", "upper"), None),  # by `lower`
    "HalfNormal": (("sigma",), True),
    "HalfCauchy": (("beta",), True),
    "LogNormal": (("mu", "sigma"), True),
    "Gamma": (("alpha", "beta"), True),
    "Exponential": (("lam",), True),
    "Uniform": (("lower", "upper"), None),
}

#: Parameters that must stay positive: their prior needs positive support.
POSITIVE = frozenset({
    "K", "K_dyn", "mu_d_ref", "mu_s0", "beta_s", "mu_ref_slider", "mu_s_static", "mu_s0_slider",
    "beta_s_slider", "f_min",
})


@dataclass(frozen=True)
class Prior:
    """A named PyMC distribution with its arguments."""

    dist: str
    args: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.dist not in _DISTRIBUTIONS:
            raise ValueError(f"unknown distribution {self.dist!r}; "
                             f"use one of {', '.join(_DISTRIBUTIONS)}")

    def __hash__(self):
        return hash((self.dist, tuple(sorted(self.args.items()))))

    def __str__(self):
        inner = ", ".join(f"{k}={v:g}" for k, v in self.args.items())
        return f"{self.dist}({inner})"

    @property
    def positive(self) -> bool:
        """True when the support lies in (0, ∞) or [0, ∞)."""
        flag = _DISTRIBUTIONS[self.dist][1]
        if flag is None:
            return self.args.get("lower", -math.inf) >= 0
        return flag

    def pymc_dist(self):
        """The unnamed PyMC distribution (``pm.X.dist(**args)``)."""
        # PyMC when a model is built: janssen check reads the priors only (pymc: +1 s)
        import pymc as pm

        return getattr(pm, self.dist).dist(**self.args)

    def center(self) -> float:
        """A typical value (mean or median) used for initial values."""
        a = self.args
        if self.dist in ("Normal", "StudentT"):
            return a["mu"]
        if self.dist == "TruncatedNormal":
            return max(a["mu"], a.get("lower", -math.inf) + 1e-3 * a["sigma"])
        if self.dist == "HalfNormal":
            return a["sigma"] * math.sqrt(2 / math.pi)
        if self.dist == "HalfCauchy":
            return a["beta"]
        if self.dist == "LogNormal":
            return math.exp(a["mu"])
        if self.dist == "Gamma":
            return a["alpha"] / a["beta"]
        if self.dist == "Exponential":
            return 1 / a["lam"]
        return 0.5 * (a["lower"] + a["upper"])

    def scale(self) -> float:
        """A typical spread, used to scale unconstrained product variables."""
        a = self.args
        if "sigma" in a:
            return a["sigma"] * (self.center() if self.dist == "LogNormal" else 1.0)
        if self.dist == "Uniform":
            return (a["upper"] - a["lower"]) / math.sqrt(12)
        if self.dist == "Gamma":
            return math.sqrt(a["alpha"]) / a["beta"]
        return self.center()


def _tn(mu, sigma, lower=0.0):
    return Prior("TruncatedNormal", {"mu": mu, "sigma": sigma, "lower": lower})


#: Default priors. Forces' noise is relative (on log F), the slider's µ noise relative
#: (sd σ·µ), the tripod's angle noise absolute [deg].
DEFAULT_PRIORS = {
    "K": _tn(1.08, 0.05),
    "K_dyn": _tn(1.0, 0.5),
    "kappa": Prior("Normal", {"mu": 0.0, "sigma": 0.1}),
    "mu_d_ref": _tn(0.15, 0.1),
    "b": Prior("Normal", {"mu": 0.0, "sigma": 0.03}),
    "b_col": Prior("Normal", {"mu": 0.0, "sigma": 0.03}),
    "c_rh": Prior("Normal", {"mu": 0.0, "sigma": 0.01}),
    "mu_s0": _tn(0.17, 0.1),
    "beta_s": Prior("HalfNormal", {"sigma": 0.05}),
    "c_rh_s": Prior("Normal", {"mu": 0.0, "sigma": 0.01}),
    "c_rh_beta_s": Prior("Normal", {"mu": 0.0, "sigma": 0.001}),
    "f_min": _tn(7.0, 5.0),
    "f_min_slope": Prior("Normal", {"mu": 0.0, "sigma": 1.0}),
    "sigma_f_min": Prior("HalfNormal", {"sigma": 0.5}),
    "mu_ref_slider": _tn(0.15, 0.1),
    "b_slider": Prior("Normal", {"mu": 0.0, "sigma": 0.03}),
    "c_rh_slider": Prior("Normal", {"mu": 0.0, "sigma": 0.01}),
    "mu_s_static": _tn(0.17, 0.1),
    "mu_s0_slider": _tn(0.45, 0.2),
    "beta_s_slider": Prior("HalfNormal", {"sigma": 0.05}),
    "sigma_slider_stickslip": Prior("HalfNormal", {"sigma": 0.1}),
    "rho_slider_stickslip": Prior("Uniform", {"lower": -0.99, "upper": 0.99}),
    "sigma_column": Prior("HalfNormal", {"sigma": 0.05}),
    "sigma_slider": Prior("HalfNormal", {"sigma": 0.1}),
    "sigma_stickslip": Prior("HalfNormal", {"sigma": 0.05}),
    "sigma_static": Prior("HalfNormal", {"sigma": 0.05}),
    "sigma_tilt": Prior("HalfNormal", {"sigma": 1.0}),
    "sigma_wall_stress": Prior("HalfNormal", {"sigma": 0.1}),
}

#: Why each default is what it is (printed by ``janssen check``).
RATIONALE = {
    "K": "no static Janssen file: the paper's static Janssen + tripod K = 1.08 ± 0.05 "
         "stands in for them; with one: weak TruncatedNormal(1, 0.5) (K counted once)",
    "K_dyn": "K of the flowing column at the anchor velocity (K_moves; the geometric mean "
             "of the column's velocities): always the weak TruncatedNormal(1, 0.5), since "
             "no experiment at rest measures it; K_dyn = static K is a check, not a prior",
    "kappa": "K(V) ∝ V^κ (K_moves): d log10 K / d log10 V, either sign; ±0.1 covers the "
             "paper's gap (K falling ≈ 12 % over the column's decade, κ ≈ −0.055)",
    "mu_d_ref": "positive, weakly informative (paper: 0.13 at 16 µm/s)",
    "b": "velocity strengthening per decade, either sign (paper: 0.01–0.03)",
    "b_col": "column's own velocity strengthening (paper: 0.012)",
    "c_rh": "humidity slope per % RH, either sign",
    "mu_s0": "positive; tripod short-time µs = 0.17",
    "beta_s": "aging rate per decade, positive (paper: 0.018)",
    "c_rh_s": "humidity slope of µs0 per % RH",
    "c_rh_beta_s": "humidity slope of the aging rate βs per % RH, either sign: the paper "
                   "finds aging strongly humidity-dependent (ΔF against RH at 50 nm/s) "
                   "without a number; ±0.001 lets βs move by ±0.04, twice its RH 45 % "
                   "value, over a 40 % RH span",
    "f_min": "F_min level [N] at V_ref, the force after a slip; positive, weak: the "
             "paper's 77 mm column slips down to ≈ 6–7 N, sd 5 N covers 0–17 N (set "
             "another for another column height)",
    "f_min_slope": "F_min per decade of velocity [N], either sign; the paper sees no "
                   "noticeable variation, ±1 N covers a rise like the steady force's "
                   "(≈ 0.4 N per decade at 77 mm)",
    "sigma_f_min": "absolute noise of the observed F_min [N]; sd 0.5 N, a few per cent "
                   "of the level",
    "mu_ref_slider": "positive, weakly informative",
    "b_slider": "slider velocity strengthening (paper: 0.027)",
    "c_rh_slider": "slider humidity slope per % RH",
    "mu_s_static": "positive, weak: sd 0.1 about the paper's tripod µs = 0.170 (± 0.005, "
                   "20× narrower), so that a tripod's angles decide µs and the paper's "
                   "own tripod is not counted again (as K is counted once); the bundled "
                   "tripod.csv gives sd 0.001",
    "mu_s0_slider": "slider on a spring, µs at 1 s; positive, weakly informative around "
                    "paper-on-paper µs ≈ 0.3–0.6 (a rough range, Heslot et al. 1994)",
    "beta_s_slider": "slider aging per decade, positive; paper-on-paper ≈ 0.01–0.05 "
                     "(a rough range, Heslot et al. 1994)",
    "sigma_slider_stickslip": "relative scatter of a slider's strength from cycle to cycle "
                              "(on log F_max at the observed stick time; with "
                              "rho_slider_stickslip the innovation); real records scatter "
                              "~10 %",
    "rho_slider_stickslip": "cycle-to-cycle correlation of a record's strength scatter (a "
                            "track whose strength varies along it); flat on (-0.99, 0.99)",
    "sigma_column": "relative force noise (on log F)",
    "sigma_slider": "relative noise of µ (sd σ·µ, as simulate draws it; PSIS-LOO on the "
                    "bundled slider files: relative over absolute by Δelpd 3.0 ± 1.0 and "
                    "0.0 ± 1.0); sd 0.1, a 10 % scatter",
    "sigma_stickslip": "relative scatter of the column's strength from cycle to cycle (S(t) e^ε, "
                       "ε ~ N(0, σ)); F_max scatters by σ/J, J = dε/d log F_max",
    "sigma_static": "relative noise of static Janssen forces",
    "sigma_tilt": "tripod angle noise [deg]",
    "sigma_wall_stress": "relative noise of the wall normal stress (on log σ_rr); sd 0.1: a "
                         "wall sensor under a granular packing reads the local, fluctuating "
                         "contact forces of a few beads, a scatter of several per cent, wider "
                         "than the piston's force (sigma_column, sd 0.05)",
}

#: The weak K prior used when a static Janssen file is fitted: the data then carry
#: the static K, and the paper's 1.08 ± 0.05 (itself static Janssen + tripod) would
#: count it twice. Janssen's K lies between Rankine's active and passive
#: coefficients, (1 − sin φ)/(1 + sin φ) ≈ 0.3 and its inverse ≈ 3 for a bead
#: friction angle φ ≈ 30°, and measured values fall between ~0.5 and ~2: a
#: truncated normal about 1 with sd 0.5 spans that and is flat at the data's scale.
K_WEAK_PRIOR = _tn(1.0, 0.5)

#: Parameters that are a stress redirection coefficient (the K-prior rule applies).
K_PRIOR_NAMES = ("K", "K_dyn")


def k_prior_defaults(kinds) -> dict:
    """Default priors of ``K`` and ``K_dyn`` for data of the given file ``kinds``.

    ``K_dyn`` (the flowing column's K in ``K_moves``) is always weak: nothing
    at rest measures it, and whether it meets the static K is tested
    (:mod:`janssen.inference.gap.wall`), not assumed. For ``K``: with a
    static Janssen file (the data whose likelihood holds K, with the tripod's
    µs), K is counted once: the weak :data:`K_WEAK_PRIOR`. Without
    one, the paper's static Janssen + tripod result ``TruncatedNormal(1.08,
    0.05)`` stands in for those data. A tripod alone carries no K (it sees µs
    only), so it does not change the rule.

    Returns
    -------
    dict
        ``{name: Prior}`` for :data:`K_PRIOR_NAMES`, to be overridden by the
        user's ``--prior``.
    """
    weak = "static_janssen" in set(kinds)
    return {"K": K_WEAK_PRIOR if weak else DEFAULT_PRIORS["K"], "K_dyn": K_WEAK_PRIOR}


def k_prior_rule(kinds) -> str:
    """Which K prior applied, in words (for ``janssen check`` and the gap report)."""
    if "static_janssen" in set(kinds):
        return (f"K prior: weak {K_WEAK_PRIOR} because a static Janssen file is fitted "
                "(the static K comes from the data, counted once)")
    return (f"K prior: the paper's {DEFAULT_PRIORS['K']} (static Janssen + tripod) because "
            "no static Janssen file is fitted")


#: Priors of the run-to-run spread ``NAME_pop_sd`` of a pooled parameter
#: (:mod:`.pooling`): on ``log NAME`` for a positive parameter (a relative spread: 0.05 is
#: about 5 % from run to run), on ``NAME`` itself [its units] for a signed one. Each is
#: a half-normal whose scale is the spread a lab would find surprising: about half the
#: prior mass lies below 0.67 × the scale, 95 % below 2 × the scale.
POP_SD_PRIORS = {
    "mu_d_ref": Prior("HalfNormal", {"sigma": 0.1}),
    "mu_ref_slider": Prior("HalfNormal", {"sigma": 0.1}),
    "mu_s0": Prior("HalfNormal", {"sigma": 0.1}),
    "mu_s_static": Prior("HalfNormal", {"sigma": 0.1}),
    "mu_s0_slider": Prior("HalfNormal", {"sigma": 0.1}),
    "K": Prior("HalfNormal", {"sigma": 0.05}),
    "b": Prior("HalfNormal", {"sigma": 0.01}),
    "b_slider": Prior("HalfNormal", {"sigma": 0.01}),
    "b_col": Prior("HalfNormal", {"sigma": 0.01}),
    "c_rh": Prior("HalfNormal", {"sigma": 0.003}),
    "c_rh_slider": Prior("HalfNormal", {"sigma": 0.003}),
    "c_rh_s": Prior("HalfNormal", {"sigma": 0.003}),
    "beta_s": Prior("HalfNormal", {"sigma": 0.3}),
    "noise": Prior("HalfNormal", {"sigma": 0.3}),
}

#: Why each population spread prior is what it is (``janssen check --pool``).
POP_SD_RATIONALE = {
    "level": "sd of log µ from run to run; HalfNormal(0.1): a friction level that moves by "
             "a few per cent between days or bead batches is ordinary, 20 % (twice the "
             "scale) would be surprising (the paper's levels: 0.13-0.17 over its setups)",
    "K": "sd of log K from run to run; HalfNormal(0.05): K follows the packing, which a "
         "refilled column reproduces to a few per cent; 10 % would be surprising",
    "slope": "sd of the slope from run to run [its units]; HalfNormal(0.01 per decade, "
             "0.003 per % RH): the paper's b is 0.01-0.03, a run-to-run spread as large "
             "as b itself would be surprising",
    "beta_s": "sd of log βs from run to run; HalfNormal(0.3): aging rates are noisy, a "
              "factor 1.8 (two sd) between runs would be surprising",
    "noise": "sd of log σ from run to run; HalfNormal(0.3): a noise level that changes by "
             "a factor 1.8 (two sd) between runs of one instrument would be surprising",
}


def pop_sd_prior(name: str) -> tuple[Prior, str]:
    """The prior of ``NAME_pop_sd`` and why (:data:`POP_SD_PRIORS`)."""
    if name.startswith("sigma_"):
        return POP_SD_PRIORS["noise"], POP_SD_RATIONALE["noise"]
    if name.startswith("mu_"):
        return POP_SD_PRIORS[name], POP_SD_RATIONALE["level"]
    if name in ("K", "beta_s"):
        return POP_SD_PRIORS[name], POP_SD_RATIONALE[name]
    return POP_SD_PRIORS[name], POP_SD_RATIONALE["slope"]


_PRIOR_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*([A-Za-z]+)\s*\((.*)\)\s*$")


def parse_prior(text: str) -> tuple[str, Prior]:
    """Parse ``NAME=Dist(a, b, key=c)`` into ``(NAME, Prior)``.

    Raises
    ------
    ValueError
        With a one-line message when the text is not of that form, the
        distribution is unknown, an argument is not a number, or a parameter
        that must be positive gets a prior with negative support.
    """
    m = _PRIOR_RE.match(text)
    if not m:
        raise ValueError(f"--prior {text!r}: expected NAME=Dist(args), "
                         "e.g. K=TruncatedNormal(1.08, 0.1, lower=0)")
    name, dist, inner = m.groups()
    if dist not in _DISTRIBUTIONS:
        raise ValueError(f"--prior {text!r}: unknown distribution {dist!r}; "
                         f"use one of {', '.join(_DISTRIBUTIONS)}")
    positional, _ = _DISTRIBUTIONS[dist]
    args = {}
    parts = [s.strip() for s in inner.split(",") if s.strip()]
    for i, part in enumerate(parts):
        key, _, value = part.rpartition("=")
        key = key.strip() or (positional[i] if i < len(positional) else None)
        if key not in positional:
            raise ValueError(f"--prior {text!r}: {dist} takes {', '.join(positional)}")
        try:
            args[key] = float(value)
        except ValueError:
            raise ValueError(f"--prior {text!r}: {value.strip()!r} is not a number") from None
    prior = Prior(dist, args)
    try:
        prior.pymc_dist()
    except Exception as err:  # PyMC's own argument checks
        raise ValueError(f"--prior {text!r}: {err}") from None
    if name in POSITIVE and not prior.positive:
        raise ValueError(f"--prior {text!r}: {name} must be positive; use a prior with "
                         "positive support (TruncatedNormal(..., lower=0), LogNormal, ...)")
    return name, prior


def prior_for(name: str, overrides: dict | None = None) -> Prior:
    """The prior of parameter ``name``: an override if given, else the default."""
    if overrides and name in overrides:
        return overrides[name]
    return DEFAULT_PRIORS[name]
