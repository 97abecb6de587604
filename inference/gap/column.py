"""The friction the column sees under each law, per posterior draw (figures and checks)."""

import numpy as np
from janssen.models import PAPER
from janssen.models.scenes import column_product

__all__ = ["column_friction", "parameter_draws"]


def column_friction(posterior, law, *, velocity_um_s, rh_pct=None, fixed=None,
                    constants=None, anchor_decades=0.0):
    """``K(V)·µ(V, RH) / K`` of the column under ``law``, per posterior draw.

    Evaluates :func:`janssen.models.scenes.column_product`, the same function
    the model is built from, on posterior draws (``tests/test_gap.py`` checks
    it against the model's log-likelihood):

    - ``shared``: ``µ = µd_ref + b_slider·d + c·ΔRH``;
    - ``K_moves``: ``10^(κ d_K)·(µd_ref + b_slider·d + c·ΔRH)``,
      ``d_K = d − anchor_decades`` (K(V) = K_dyn·(V/V_anchor)^κ);
    - ``mu_differs``: ``µd_ref + b_col·d + c·ΔRH``;

    with ``d = log10(V/V_ref)``, ``ΔRH = RH − RH_ref`` and ``c`` the column's
    ``c_rh`` if the model holds it, else the slider's ``c_rh_slider``, else 0.
    Divided by the constant K this is the column's µ on the paper's Fig. 3a
    (p(V)/K).

    Parameters
    ----------
    posterior : xarray.Dataset
        Posterior of a fit with ``column_law=law``.
    law : str
        One of :data:`GAP_LAWS`.
    velocity_um_s, rh_pct : array_like
        Where to evaluate (broadcast together); ``rh_pct`` None means RH_ref.
    fixed : dict, optional
        Values of parameters fixed in the fit (absent from the posterior).
    constants : Constants, optional
    anchor_decades : float
        log10(V_anchor/V_ref) of K_moves (the fit's
        ``timing["settings"]["k_anchor_decades"]``).

    Returns
    -------
    mu : ndarray, shape (draws, points)
    p : ndarray, shape (draws, points)
        ``K(V)·µ(V, RH)``, the product the Janssen force sees.
    """
    c = constants or PAPER

    def draws(name):
        return parameter_draws(posterior, fixed, name, column=True)

    v = np.atleast_1d(np.asarray(velocity_um_s, float))[None, :]
    rh = None if rh_pct is None else np.atleast_1d(np.asarray(rh_pct, float))[None, :]
    c_rh = draws("c_rh") if _holds(posterior, fixed, "c_rh") else draws("c_rh_slider")
    b = draws("b_col") if law == "mu_differs" else draws("b_slider")
    K = draws("K_dyn") if law == "K_moves" else draws("K")
    decades = np.log10(v / c.v_ref_um_s)
    p = column_product(K=K, mu_ref=draws("mu_d_ref"), decades=decades,
                       d_rh=0.0 if rh is None else rh - c.rh_ref_pct, b=b, c_rh=c_rh,
                       kappa=draws("kappa") if law == "K_moves" else 0.0,
                       k_decades=decades - (anchor_decades or 0.0))
    p = np.broadcast_to(p, np.broadcast_shapes(np.shape(p), np.shape(K), v.shape))
    return p / K, p


def _holds(posterior, fixed, name) -> bool:
    return name in posterior or name in (fixed or {})


def parameter_draws(posterior, fixed, name, *, column=False):
    """Draws of ``name`` (as a (draws, 1) column if asked), its fixed value, or 0.

    A pooled parameter (``--pool``: one value per run) gives its population's
    ``NAME_pop_mean``, the population median of a positive level: the gap's curves,
    delta_b's slopes and K(V) = p/µ_slider are the population's (:mod:`.pooling`)."""
    if name in posterior and posterior[name].ndim > 2 and f"{name}_pop_mean" in posterior:
        name = f"{name}_pop_mean"
    if name in posterior:
        da = posterior[name]
        return np.asarray(da, float).reshape(-1, 1) if column else da
    return float((fixed or {}).get(name, 0.0))
