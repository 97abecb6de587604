"""The public Python API: ``janssen.load``, ``fit``, ``gap``, ``design``, ``events``,
``simulate``, ``check``.

Each function is a thin layer over the library that the command line runs
(:mod:`janssen.inference`), with plain Python arguments in place of the
command's options, so that a script or a notebook gets what ``janssen fit``,
``janssen gap``, ``janssen events``, ``janssen simulate`` and ``janssen check``
compute, number for number::

    import janssen

    datasets = janssen.load(["data/column_velocity_rh.csv", "data/tripod.csv"])
    result = janssen.fit(datasets, draws=1000, seed=1)
    result.summary["p"]           # {"mean": ..., "sd": ..., "ci_low": ..., ...}
    result.tree                   # the posterior as an xarray DataTree
    result.plot("figures/")       # the PNG figures of ``janssen fit --out``

The package imports these lazily (``janssen/__init__.py``, PEP 562), so that
``import janssen`` and ``janssen --help`` load neither NumPy nor PyMC; PyMC is
imported by the first fit. ``janssen.design`` is ``janssen design`` (DESIGN.md §7).
"""

from pathlib import Path

from janssen.inference import fitting
from janssen.inference.cli import build_parser
from janssen.inference.errors import UsageError
from janssen.inference.pooling.report import pool_plan
from janssen.models.constants import PAPER

__all__ = ["load", "fit", "gap", "design", "events", "simulate", "check"]

#: The default of the command line's ``--seed`` (read from its parser, the one place it
#: is written): ``janssen.fit(files)`` and ``janssen fit FILE...`` draw the same numbers.
DEFAULT_SEED = build_parser().parse_args(["fit"]).seed


def _paths(paths) -> list:
    """One path (or dataset) or many, as a list (a str, Path or Dataset alone is one)."""
    if isinstance(paths, (str, Path)) or hasattr(paths, "scene"):
        return [paths]
    return list(paths)


def _datasets(data) -> list:
    """Datasets as given, or loaded from paths (:func:`load`)."""
    items = _paths(data) if data is not None else []
    if items and all(isinstance(item, (str, Path)) for item in items):
        return load(items)
    if not items:
        return load(None)
    return items


def _constants(constants):
    """The paper's constants with ``constants`` (``{name: value}``) replaced."""
    if constants is None or not isinstance(constants, dict):
        return constants or PAPER
    try:
        return PAPER.with_values(**constants)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _prior_texts(priors) -> list:
    """``{"K": "Normal(1.08, 0.1)"}`` as the command line's ``K=Normal(1.08, 0.1)``."""
    return [f"{name}={text}" for name, text in (priors or {}).items()]


def load(paths=None, *, velocity_um_s=None, stiffness_N_m=None, normal_load_N=None) -> list:
    """Read CSV files into datasets, as ``janssen fit FILE...`` reads them.

    Every file is checked by the one reader (``janssen.inference.reading``):
    its scene is decided by its columns, and a file that breaks a rule raises
    :class:`~janssen.inference.errors.InputError` naming the file, row and
    column. A raw force record (``time_s, force_N``) is reduced to its slip
    events, or to its steady mean force, on the way.

    Parameters
    ----------
    paths : str, Path or list of them, optional
        The files; none: the bundled default dataset (``janssen fit`` with no file).
        :func:`janssen.data.path` gives the path of a bundled file by name.
    velocity_um_s : float, optional
        Drive velocity V [µm/s] of a force record that has no ``velocity_um_s``
        column (``--set velocity_um_s=V``).
    stiffness_N_m : float, optional
        Spring stiffness k [N/m] of a slider on a spring, for records and event
        tables without that column (``--set stiffness_N_m=K``).
    normal_load_N : float, optional
        Normal load F_N [N] of a slider on a spring, for records and event tables
        without that column (``--set normal_load_N=F``). A record with a normal
        load and no height is a slider on a spring.

    Returns
    -------
    list of janssen.inference.loading.Dataset
        One per file, in the order given.
    """
    setup = {name: float(value) for name, value in (("velocity_um_s", velocity_um_s),
                                                    ("stiffness_N_m", stiffness_N_m),
                                                    ("normal_load_N", normal_load_N))
             if value is not None}
    return fitting.load_inputs(None if paths is None else _paths(paths), setup=setup)


def fit(datasets=None, *, engine="nuts", draws=1000, tune=None, chains=2, seed=DEFAULT_SEED,
        priors=None, fixed=None, constants=None, at=None, ci_prob=0.94,
        predictive=True, pool=(), warm_start=None) -> "fitting.FitResult":
    """Fit the model of a set of files: ``janssen fit FILE...`` as a function.

    The model is the union of the files' scenes and holds only the parameters
    their data inform (DESIGN.md §3); ``janssen.check`` lists them before any
    sampling.

    Parameters
    ----------
    datasets : list of Dataset, or str, Path or list of paths, optional
        From :func:`load`, or paths to load; none: the bundled default dataset.
    engine : str
        ``"nuts"`` (the default), ``"nutpie"``, ``"laplace"``, ``"advi"`` or ``"grid"``.
    draws : int
        Posterior draws per chain.
    tune : int, optional
        Tuning steps per chain (None: the engine's default).
    chains : int
        Number of chains.
    seed : int
        Random seed; the default is the command line's, so that ``janssen.fit(files)``
        and ``janssen fit FILE...`` give the same numbers.
    priors : dict, optional
        ``{parameter: "Dist(args)"}``, e.g. ``{"K": "TruncatedNormal(1.08, 0.1, lower=0)"}``
        (``--prior``).
    fixed : dict, optional
        ``{parameter or product: value}`` held fixed, e.g. ``{"p": 0.14}`` (``--set``).
    constants : dict or Constants, optional
        Geometry and material constants to change, e.g. ``{"radius_m": 0.02}``
        (``--set``); the paper's otherwise.
    at : list of dict, optional
        Conditions at which to report µd, p and µs(t), each a dict of
        ``velocity_um_s``, ``rh_pct``, ``stick_time_s``; a name left out takes
        the data's median (``--at``). None: one set at the data's median conditions.
    ci_prob : float
        Mass of the credible intervals.
    predictive : bool
        Compute the log-likelihood and posterior-predictive groups, which the
        figures (:meth:`~janssen.inference.fitting.FitResult.plot`) and LOO need.
    pool : iterable of str
        Parameters with one value per file (or per value of a ``run`` column), drawn
        from a fitted population ``NAME_pop_mean``, ``NAME_pop_sd`` (``--pool``,
        DESIGN.md §8); each run's summary is in ``.runs``.
    warm_start : FitResult, optional
        An earlier fit (engine ``"nuts"``) of the same design, the same files or others
        of the same columns: each chain starts from that fit's adapted step size and
        metric and tunes its step size alone for a short phase
        (``janssen.inference.engines.WARM_START_TUNE`` steps unless ``tune`` is
        given), from these data's own starts: about 0.07 s less CPU for a second
        fit of ``stickslip.csv`` (``python -m janssen.inference.validation.bench_refit``).
        Never implicit: without it a fit's draws do not depend on what the process
        fitted before. ``timing["warm_started_from_fit"]`` records it.

    Returns
    -------
    janssen.inference.fitting.FitResult
        ``.summary`` (per parameter: mean, sd, ci_low, ci_high, ess_bulk, r_hat),
        ``.runs`` (a pooled fit's runs),
        ``.diagnostics``, ``.adequacy`` (does the model describe the data),
        ``.tree`` (the posterior DataTree) and ``.plot(out_dir)``.

    Raises
    ------
    janssen.inference.errors.InputError
        A file, a prior, a setting or a condition the model cannot take; a
        ``warm_start`` from another engine or design.
    """
    datasets = _datasets(datasets)
    constants = _constants(constants)
    fitting.check_budget(draws=draws, tune=tune, chains=chains, ci_prob=ci_prob)
    fixed = dict(fixed or {})
    parsed = fitting.parse_priors(_prior_texts(priors))
    requested = [dict(conditions) for conditions in at or ()]
    fitting.check_conditions(datasets, requested, fixed, constants)
    pool = tuple(pool or ())
    pool_plan(datasets, pool, fixed, constants)  # a refusal before sampling
    return fitting.fit(datasets, engine=engine, draws=draws, tune=tune, chains=chains,
                       seed=seed, priors=parsed, fixed=fixed, constants=constants,
                       ci_prob=ci_prob, predictive=predictive, at=requested or None,
                       pool=pool, warm_start=warm_start)


def gap(datasets, *, engine="nuts", draws=1000, tune=None, chains=2, seed=DEFAULT_SEED,
        priors=None, fixed=None, constants=None, ci_prob=0.94, pool=()):
    """Does the column's weaker velocity strengthening come from K or from µ?

    ``janssen gap COLUMN.csv SLIDER.csv [TRIPOD.csv STATIC_JANSSEN.csv]`` as a
    function: the three column laws (``shared``, ``K_moves``, ``mu_differs``)
    fitted to the same data, compared by PSIS-LOO, checked under one wall law
    against the static K, with the sensitivity to priors and anchors, and a
    verdict in words.

    Parameters
    ----------
    datasets : list of Dataset, or list of paths
        A column file at several velocities first, then a slider file, and
        optionally tripod and static Janssen files (the information on K).
    engine, draws, tune, chains, seed, priors, fixed, constants, ci_prob
        As for :func:`fit`, used for every law's fit.
    pool : iterable of str
        Levels (``mu_d_ref``, ``mu_ref_slider``, ``mu_s_static``) or noise terms with
        one value per file (or ``run`` value) in every law, drawn from a population
        (``--pool``); the slopes the gap compares stay shared.

    Returns
    -------
    janssen.inference.gap.GapResult
        ``.verdict`` (the answer in words), ``.findings``, ``.delta_b``
        (b_slider − b_col), ``.kappa``, ``.loo``, ``.one_wall_law``, ``.sensitivity``;
        :func:`janssen.inference.gap.format_report` gives the terminal report.
    """
    # PyMC and ArviZ (the gap package imports them at its top): +1-2 s that
    # `import janssen`, load and check need not pay
    from janssen.inference.gap import load_in_order, run_gap

    items = _paths(datasets)
    if items and all(isinstance(item, (str, Path)) for item in items):
        items = load_in_order(items)
    fitting.check_budget(draws=draws, tune=tune, chains=chains, ci_prob=ci_prob)
    return run_gap(items, engine=engine, draws=draws, tune=tune, chains=chains, seed=seed,
                   priors=fitting.parse_priors(_prior_texts(priors)), fixed=dict(fixed or {}),
                   constants=_constants(constants), ci_prob=ci_prob, pool=tuple(pool or ()))


def design(datasets, *, target, menu=None, budget_h=None, draws=500, chains=2,
           seed=DEFAULT_SEED, outer=400, priors=None, fixed=None, constants=None):
    """Which measurement to make next: ``janssen design FILE... --target NAME`` as a function.

    Parameters
    ----------
    datasets : list of Dataset, or list of paths
        The fitted files (for ``target="gap"``: a column file, a slider file and
        optionally tripod and static Janssen files, in that order).
    target : str
        A parameter or product of the fit (``beta_s``, ``b_slider``, ``p``, ``K``...),
        or ``"gap"`` (which law holds: shared, K_moves, mu_differs).
    menu : path or list of dict, optional
        A menu CSV or its candidates (``{"scene": ..., "velocity_um_s": ...,
        "repeats": ...}``); None: the default menu
        (``janssen.inference.design.menu.default_menu``).
    budget_h : float, optional
        Lab hours of a greedy batch; None: the one best candidate per hour.
    draws, chains, seed : int
        The fit's sampling budget (each law's for the gap) and the seed.
    outer : int
        Simulated experiments per candidate (per law for the gap).
    priors, fixed, constants
        As for :func:`fit`.

    Returns
    -------
    janssen.inference.design.DesignResult
        ``.candidates`` (menu order: ``eig``, ``eig_se``, ``cost_h``, ``rank``...),
        ``.recommended``; ``janssen.inference.design.report.format_report`` and
        ``design_json`` give the command's text and JSON.
    """
    # PyMC when the fit runs; the design package is NumPy until then
    from janssen.inference.design import run_design
    from janssen.inference.design.menu import read_menu
    from janssen.inference.gap import load_in_order

    items = _paths(datasets)
    if items and all(isinstance(item, (str, Path)) for item in items):
        items = load_in_order(items) if target == "gap" else load(items)
    fitting.check_budget(draws=draws, tune=None, chains=chains, ci_prob=0.94)
    if isinstance(menu, (str, Path)):
        menu = read_menu(menu)
    return run_design(items, target=target, menu=menu, budget_h=budget_h, draws=draws,
                      chains=chains, seed=seed, outer=outer,
                      priors=fitting.parse_priors(_prior_texts(priors)),
                      fixed=dict(fixed or {}), constants=_constants(constants))


def events(trace, *, velocity_um_s=None, stiffness_N_m=None, output=None):
    """The slip events of a raw force record: ``janssen events TRACE.csv`` as a function.

    Parameters
    ----------
    trace : str or Path
        A force record (``time_s, force_N``, optionally ``velocity_um_s`` ...).
    velocity_um_s : float, optional
        Drive velocity V [µm/s] when the record has no ``velocity_um_s`` column;
        without either, what needs V (kV, the effective stiffness, the verdict)
        is NaN.
    stiffness_N_m : float, optional
        Spring (probe) stiffness k [N/m] the loading slope is compared with as
        kV (default: the paper's probe).
    output : str or Path, optional
        Also write the events table there (EVENTS.csv, as the command does).

    Returns
    -------
    janssen.inference.events.EventsResult
        ``.events`` (one row per complete stick-slip cycle), ``.regime``
        (``"stick-slip"`` or ``"steady"``) and ``.summary`` (with the verdict).
    """
    # pandas-bearing (+0.3-0.7 s): only when a record is reduced
    from janssen.inference.events import reduce_trace, write_events

    if output is not None:
        result, _, _ = write_events(trace, output, velocity_um_s=velocity_um_s,
                                    stiffness_N_m=stiffness_N_m)
        return result
    constants = PAPER if stiffness_N_m is None else _constants(
        {"stiffness_N_m": stiffness_N_m})
    result, _, _ = reduce_trace(trace, velocity_um_s=velocity_um_s, constants=constants,
                                need_velocity=False)
    return result


def simulate(scene, design, *, params, noise=0.0, seed=0, constants=None):
    """Simulate a dataset from a design: ``janssen simulate`` as a function.

    Parameters
    ----------
    scene : str
        ``"column"``, ``"slider"``, ``"stickslip"``, ``"slider_stickslip"``,
        ``"static"`` (tripod or static Janssen, by the design's columns) or
        ``"wall_stress"`` (a wall normal-stress sensor: ``wall_stress_Pa``).
    design : str, Path or pandas.DataFrame
        The controlled variables, one row per measurement (a design CSV such as
        ``data/designs/column_height_16um.csv``, or a table).
    params : dict
        ``{parameter: value}`` (DESIGN.md §6 names, e.g. ``K``, ``mu_d_ref``,
        ``b``); a product such as ``p`` means µ = p/K.
    noise : float
        Relative noise level (0: the exact forward values).
    seed : int
        Seed of the noise.
    constants : dict or Constants, optional
        Constants to change (the paper's otherwise).

    Returns
    -------
    pandas.DataFrame
        The design's columns followed by the scene's observed ones (the file
        ``janssen simulate -o OUT.csv`` writes, before its rounding to 10 digits).
    """
    # pandas-bearing (+0.3-0.7 s): only when a dataset is simulated
    from janssen.inference.settings import resolve_products
    from janssen.inference.simulation import SETTABLE_PRODUCTS, read_design
    from janssen.inference.simulation import simulate as simulate_design

    table = read_design(design) if isinstance(design, (str, Path)) else design
    return simulate_design(scene, table, params=resolve_products(dict(params),
                                                                 SETTABLE_PRODUCTS),
                           noise_rel=noise, seed=seed, constants=_constants(constants))


def check(datasets=None, *, priors=None, fixed=None) -> dict:
    """Validate files, name their scenes and list the parameters the model would hold.

    ``janssen check FILE... --json`` as a function; nothing is sampled and PyMC
    is not imported.

    Parameters
    ----------
    datasets : list of Dataset, or str, Path or list of paths, optional
        From :func:`load`, or paths to load; none: the bundled default dataset.
    priors : dict, optional
        Prior overrides, as for :func:`fit`: the report shows the priors the fit
        would use.
    fixed : dict, optional
        Fixed values, as for :func:`fit`.

    Returns
    -------
    dict
        ``files`` (path, scene, kind, rows), ``scene``, ``parameters`` (each with
        its prior and why, or the value it is fixed at), ``constants``, and
        ``k_prior``, ``assumed``, ``ignored_columns`` where they apply.
    """
    settings = [f"{name}={value}" for name, value in (fixed or {}).items()]
    return fitting.check_report(_datasets(datasets), settings=settings,
                                prior_texts=_prior_texts(priors))
