"""Inputs of the gap analysis: the competing laws, the files they take, the result type.

:func:`classify` sorts loaded datasets into column, slider, static (K) and
wall-stress files; :func:`load_in_order` loads ``COLUMN.csv SLIDER.csv
[STATIC.csv | WALL_STRESS.csv ...]`` for the command line; :class:`GapResult`
holds everything :func:`.run.run_gap` found.
"""

from dataclasses import dataclass, field

from ..errors import InputError, UsageError
from ..loading import load_datasets

__all__ = ["GAP_LAWS", "STATIC_KINDS", "GapResult", "classify", "rh_values", "load_in_order"]


#: The competing column laws, in the order they are reported.
GAP_LAWS = ("shared", "K_moves", "mu_differs")


#: File kinds that may accompany the column and the slider (information on K).
STATIC_KINDS = ("tripod", "static_janssen")


@dataclass
class GapResult:
    """Everything :func:`run_gap` found.

    Attributes
    ----------
    fits : dict
        ``{law: FitResult}`` for the laws of :data:`GAP_LAWS`.
    loo : dict
        ``{law: dict}``: elpd_loo, se, p_loo, weight, max_pareto_k (after
        moment matching), max_pareto_k_psis, n_high_k, good_k,
        moment_matched (rows corrected), elpd_diff and dse against the best.
    differences : dict
        ``shared_vs_best`` and ``K_moves_vs_mu_differs``: elpd difference
        (first minus second) and its standard error.
    delta_b, b_slider, b_col, kappa : dict
        Posterior summaries (mean, sd, ci_low, ci_high, ess_bulk, r_hat).
    findings : dict
        The decisions behind the verdict (see :func:`decide`).
    sensitivity : dict
        Refits under scaled priors (see :func:`run_gap`).
    verdict : str
        The answer in words.
    notes : list of str
        Humidity, the information on K, LOO reliability.
    ci_prob : float
    inputs : list of str
    timing : dict
    one_wall_law : dict
        K(V) = p(V)/µ_slider(V) and the static-K check (:func:`.wall.one_wall_law`).
    wall_draws : dict
        Its draws, for the figure.
    compiled : dict
        ``{law: CompiledLaw}`` the fits were sampled with; another dataset of
        the same design is fitted through them (``run_gap(..., compiled=)``).
    ignored_columns : dict
        ``{FILE: [column, ...]}`` of the input columns the models do not use.
    pooling : dict
        With ``--pool``: the pooled names, their runs and centring, each law's
        population and run values (:func:`.pooling.pooling_summary`); else empty.
    """

    fits: dict
    loo: dict
    differences: dict
    delta_b: dict
    b_slider: dict
    b_col: dict
    kappa: dict
    findings: dict
    sensitivity: dict
    verdict: str
    notes: list = field(default_factory=list)
    ci_prob: float = 0.94
    inputs: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    one_wall_law: dict = field(default_factory=dict)
    wall_draws: dict = field(default_factory=dict, repr=False)
    compiled: dict = field(default_factory=dict, repr=False)
    ignored_columns: dict = field(default_factory=dict)
    pooling: dict = field(default_factory=dict)


def classify(datasets) -> dict:
    """Sort datasets into ``column``, ``slider``, ``static`` and ``wall_stress`` lists.

    A wall-stress file (:mod:`janssen.models.scene_wall_stress`) reads the flowing
    column's K(V) on the column's own law, in every gap law: K constant in shared
    and mu_differs, K_dyn·(V/V_a)^κ in K_moves, so it can tell them apart where the
    forces cannot.

    Raises
    ------
    UsageError
        No column or no slider file, a file of another kind (stick-slip,
        trace, static only), or a column or slider at a single velocity.
    """
    groups = {"column": [], "slider": [], "static": [], "wall_stress": []}
    for ds in datasets:
        if ds.kind in ("column", "slider", "wall_stress"):
            groups[ds.kind].append(ds)
        elif ds.kind in STATIC_KINDS:
            groups["static"].append(ds)
        else:
            raise UsageError(f"{ds.path}: a {ds.kind} file; janssen gap takes a column file, "
                             "a slider file and optionally tripod / static Janssen / "
                             "wall-stress files")
    for kind in ("column", "slider"):
        if not groups[kind]:
            raise UsageError(f"janssen gap needs a {kind} file (COLUMN.csv SLIDER.csv "
                             "[STATIC.csv | WALL_STRESS.csv ...])")
        for ds in groups[kind]:
            if not ds.varies("velocity_um_s"):
                raise InputError(f"the {kind} data are at one velocity; the gap compares "
                                 "velocity strengthening and needs several",
                                 file=ds.path, column="velocity_um_s")
    return groups


def rh_values(datasets):
    values = set()
    for ds in datasets:
        if ds.has("rh_pct"):
            values.update(float(v) for v in ds.frame["rh_pct"].dropna().unique())
    return sorted(values)


def load_in_order(files):
    """Load ``COLUMN.csv SLIDER.csv [STATIC.csv | WALL_STRESS.csv ...]`` and check the
    order."""
    if len(files) < 2:
        raise UsageError("janssen gap needs COLUMN.csv SLIDER.csv [STATIC.csv ...]")
    datasets = load_datasets(files)
    first = datasets[0]
    if first.kind != "column":
        raise InputError(f"the first file must be a column file (steady force against "
                         f"velocity); this is a {first.kind} file", file=first.path)
    if not any(ds.kind == "slider" for ds in datasets[1:]):
        raise UsageError("janssen gap needs a slider file after the column file "
                         "(COLUMN.csv SLIDER.csv [STATIC.csv ...])")
    return datasets
