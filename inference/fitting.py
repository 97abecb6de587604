"""From CSV files to a posterior: what ``janssen fit`` and ``janssen check`` run.

:func:`fit` is the library entry point (datasets in, :class:`FitResult`
out); :func:`load_inputs` reads the files, :func:`write_outputs` writes a
fit's folder. The command bodies are in :mod:`.commands`. The default
dataset (no file given) is listed in :data:`DEFAULT_DATASETS`.

Two kinds of import sit inside the functions that need them, each marked: PyMC
(and :mod:`.engines`, which imports it; +1 s over NumPy), since ``janssen
check`` imports this module and samples nothing; and the pandas-bearing modules
(:mod:`.loading`, :mod:`.events`, :mod:`.reading`, :mod:`.figures`; pandas +0.3–0.7 s),
since a bad option of ``janssen fit`` exits 2 before any file is read (medians
of 3 fresh processes, ``python -c "import numpy; import X"`` against ``import
numpy``, two loaded cores).
"""

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from janssen.data import path as data_path
from janssen.models.constants import PAPER
from janssen.models.model_builder import frames_by_kind
from janssen.models.pooling import POOLABLE
from janssen.models.priors import (
    DEFAULT_PRIORS,
    RATIONALE,
    k_prior_defaults,
    k_prior_rule,
    parse_prior,
    prior_for,
)
from janssen.models.scenes import PRODUCTS, build_model, fixable_products, held_parameters

from . import conditions
from .adequacy import assess
from .errors import InputError, UsageError
from .output import atomic_directory
from .reuse import add_log_likelihood, add_posterior_predictive, compiled_spec, in_fits
from .settings import RECORD_SETUP, split_settings
from .summary import diagnostics, summarize

__all__ = ["FitResult", "fit", "parse_settings", "parse_priors", "result_json",
           "DEFAULT_DATASETS", "default_paths", "check_budget", "check_conditions",
           "load_inputs", "ignored_columns", "assumed_columns", "input_note",
           "declared_setup", "slider_dataset", "SLIDER_SETUP", "write_outputs",
           "beta_s_notes", "check_report", "check_pop_sd_priors"]

#: Bundled files fitted by ``janssen fit`` with no file (see data/README.md).
DEFAULT_DATASETS = ("column_height_16um.csv",)


def default_paths() -> list[Path]:
    """Paths of the bundled default datasets."""
    return [data_path(name) for name in DEFAULT_DATASETS]


@dataclass
class FitResult:
    """Everything a fit produced.

    Attributes
    ----------
    spec : ModelSpec
    tree : xarray.DataTree
        Posterior, sample stats, log likelihood, posterior predictive, observed data.
    summary : dict
        Per reported parameter: mean, sd, ci_low, ci_high, ess_bulk, r_hat.
    diagnostics : dict
        divergences, max_r_hat, min_ess_bulk, ok.
    engine : str
    ci_prob : float
    timing : dict
        wall_s (whole fit, compile included), sample_s (the engine's) and the
        phases: build_s, reuse_s (finding and filling the compiled model),
        log_likelihood_s, predictive_s (log likelihood included), summary_s,
        conditions_s, adequacy_s, and the engine's (:func:`.engines.run_engine`).
    inputs : list of str
        Files fitted.
    adequacy : dict
        Whether the model describes the data (:func:`.adequacy.assess`):
        ``ok``, ``checks``, ``verdict``. ``diagnostics`` speaks of the sampler only.
    residuals : dict
        Standardized residuals and LOO-PIT per observed variable (for figures).
    ignored : dict
        File → columns it holds that the model does not use (not read).
    assumed : dict
        File → what its absent optional columns made the fit assume.
    conditions : dict
        What :func:`.conditions.report` adds: the conditions each level refers
        to (``parameter_conditions``), the quantities at ``--at`` (``at``), α with
        its local exponent and V_c (``derived``), and ``notes`` for stderr.
    runs : dict
        ``{run: {NAME: summary}}`` of the pooled parameters (``--pool``,
        :func:`.pooling.report.run_summaries`); empty without pooling.
    adaptation : dict
        A ``nuts`` fit's adapted step size and inverse mass matrix per chain
        (:func:`.engines.adaptation_of`), what a later fit's ``warm_start`` reuses;
        empty for the other engines.
    """

    spec: object
    tree: object
    summary: dict
    diagnostics: dict
    engine: str
    ci_prob: float
    timing: dict = field(default_factory=dict)
    inputs: list = field(default_factory=list)
    adequacy: dict = field(default_factory=dict)
    residuals: dict = field(default_factory=dict, repr=False)
    ignored: dict = field(default_factory=dict)
    assumed: dict = field(default_factory=dict)
    conditions: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    adaptation: dict = field(default_factory=dict, repr=False)

    def plot(self, out_dir) -> list:
        """Write the fit's figures into ``out_dir`` (created if absent): the PNGs of
        ``janssen fit --out``, data on physical axes with posterior-predictive bands.

        Returns
        -------
        list of Path
            The figures written (``IPython.display.Image(path)`` shows one in a
            notebook).

        Raises
        ------
        ValueError
            If the fit was run without its predictive groups (``predictive=False``).
        """
        if "posterior_predictive" not in self.tree.children:
            raise ValueError("this fit has no posterior predictive: fit with predictive=True")
        # pandas-bearing, and matplotlib: imported here, not at the top (module docstring)
        from .figures import fit_figures

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        return fit_figures(self, out)


def parse_settings(texts, constants, *, setup=()):
    """Split ``--set NAME=VALUE`` into fixed parameters and changed constants.

    Any parameter name with a prior (or a product such as ``p``) is accepted
    here; whether this model holds it is checked when the model is built.
    ``setup``: the record set-up names the command accepts (``fit`` and ``check``:
    :data:`.settings.RECORD_SETUP`), read by :func:`declared_setup`, skipped here.

    Returns
    -------
    fixed : dict
        Parameter values.
    constants : Constants
        ``constants`` with the named constants replaced.
    """
    fixed, changes = split_settings(texts, [*DEFAULT_PRIORS, *PRODUCTS.values()], setup=setup)
    changes = {k: v for k, v in changes.items() if k not in RECORD_SETUP}
    try:
        constants = constants.with_values(**changes)
    except ValueError as err:
        raise UsageError(f"--set: {err}") from None
    return fixed, constants


def parse_priors(texts) -> dict:
    """``--prior NAME=Dist(args)`` texts into ``{name: Prior}``."""
    priors = {}
    for text in texts:
        try:
            name, prior = parse_prior(text)
        except ValueError as err:
            raise UsageError(str(err)) from None
        spread = name.removesuffix("_pop_sd") if name.endswith("_pop_sd") else None
        if spread is not None and spread in POOLABLE:
            # a pooled parameter's run-to-run spread (--pool; models.pooling): with few
            # runs the data barely fix it, and its prior is the user's to set
            if not prior.positive:
                raise UsageError(f"--prior {text!r}: {name} is a spread; use a prior with "
                                 "positive support (HalfNormal, HalfCauchy, LogNormal, ...)")
        elif name not in DEFAULT_PRIORS:
            raise UsageError(f"--prior {text!r}: unknown parameter {name!r}; known: "
                             f"{', '.join(DEFAULT_PRIORS)}, and NAME_pop_sd of a pooled NAME")
        priors[name] = prior
    return priors


def check_pop_sd_priors(priors, pool) -> None:
    """``--prior NAME_pop_sd`` only with ``--pool NAME`` (one line, exit 2)."""
    for name in priors:
        pooled = name.removesuffix("_pop_sd")
        if pooled != name and pooled not in pool:
            raise UsageError(f"--prior {name}: {pooled} is not pooled (give --pool {pooled})")


def _build(datasets, priors, fixed, constants, column_law="own", pool=(), pool_mode="partial"):
    try:
        held = held_parameters(datasets, column_law=column_law)
    except ValueError as err:
        raise UsageError(str(err)) from None
    check_pop_sd_priors(priors, pool)  # the API's check too (the CLI's runs first)
    for name in priors:
        if name not in held and not name.endswith("_pop_sd"):
            raise UsageError(f"--prior {name}: not a parameter of this model "
                             f"(it holds {', '.join(held)})")
    try:
        return build_model(datasets, priors=priors, fixed=fixed, constants=constants,
                           column_law=column_law, observed_as_data=True, pool=pool,
                           pool_mode=pool_mode)
    except ValueError as err:
        raise UsageError(str(err)) from None


def fit(datasets, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
        priors=None, fixed=None, constants=None, ci_prob=0.94,
        column_law="own", predictive=True, at=None, pool=(),
        pool_mode="partial", warm_start=None) -> FitResult:
    """Fit the union model of ``datasets`` and summarise it.

    Parameters
    ----------
    datasets : list of Dataset
        From :func:`janssen.inference.loading.load_datasets`.
    engine : str
        Inference engine (see :mod:`.engines`).
    draws, tune, chains, seed : int
        Sampling budget and seed.
    priors, fixed : dict, optional
        Prior overrides and fixed parameter values.
    constants : Constants, optional
        Geometry and material constants (the paper's by default).
    ci_prob : float
        Credible interval mass.
    column_law : str
        How the column's wall friction relates to the slider's
        (:data:`janssen.models.scenes.COLUMN_LAWS`).
    predictive : bool
        Add the ``log_likelihood`` and ``posterior_predictive`` groups (for
        ``--out``, figures and LOO). Each compiles a function of its own (once a
        design: :func:`.reuse.add_log_likelihood`, :func:`.reuse.add_posterior_predictive`),
        so a summary-only fit (``janssen fit --json`` without ``--out``) skips them.
    at : list of dict, optional
        Condition sets (:func:`.conditions.parse_at`) at which to report µd, p and
        µs(t); none: the data's median conditions.
    pool : iterable of str
        Parameters with one value per run, drawn from a population (``--pool``,
        :mod:`janssen.models.pooling`); every other parameter is shared.
    pool_mode : str
        ``"partial"``, or ``"none"`` (each run of a ``pool`` parameter on its own prior).
    warm_start : FitResult, optional
        An earlier ``nuts`` fit of the same design (same parameters: the same files,
        or other files of the same columns): each chain keeps that fit's adapted metric
        and step size and tunes the step size alone, :data:`.engines.WARM_START_TUNE`
        steps unless ``tune`` is given, from these data's own Laplace starts. Only on
        request: a fit's draws never depend on what the process fitted before.
        ``timing["warm_started_from_fit"]`` records it.

    Raises
    ------
    UsageError
        Among the refusals: a ``warm_start`` of another engine or design (one line).
    """
    start = time.perf_counter()  # wall_s includes importing PyMC
    # PyMC (.engines imports it) only when a fit runs (module docstring)
    from .engines import paused_gc

    with paused_gc():  # ~15 % of a small fit is the cyclic GC; see engines.paused_gc
        from .engines import EngineUnavailable, check_warm_start, run_engine  # as above

        constants = constants or PAPER
        build_start = time.perf_counter()
        spec = _build(datasets, dict(priors or {}), dict(fixed or {}), constants, column_law,
                      tuple(pool or ()), pool_mode)
        phases = {"build_s": time.perf_counter() - build_start}
        options = {}
        if warm_start is not None:  # refused before anything is compiled
            try:
                check_warm_start(_adaptation(warm_start), spec.model, engine)
            except ValueError as err:
                raise UsageError(str(err)) from None
            options["warm_start"] = warm_start.adaptation
        # The spec keeps its own model and data (the FitResult's); the fit runs on the
        # compiled model of its design, reused by every later fit of the design in this
        # process (a notebook's, an SBC's): no graph rewritten, no predictive recompiled
        # (see .reuse). The observations are pm.Data either way, so the on-disk caches
        # (compiled functions, Numba's kernels) serve any file of the design.
        fitted = spec
        # nutpie too: its compiled model is kept per PyMC model (engines._nutpie_model),
        # so only the template's is compiled once and given each fit's data (with_data)
        if in_fits() and engine in ("nuts", "laplace", "nutpie"):
            reuse_start = time.perf_counter()
            fitted, options["fn"] = compiled_spec(spec)
            phases["reuse_s"] = time.perf_counter() - reuse_start
        try:
            tree, timing = run_engine(fitted.model, engine=engine, draws=draws, tune=tune,
                                      chains=chains, seed=seed,
                                      initvals=spec.chain_initvals(chains, seed), **options)
        except EngineUnavailable as err:
            raise UsageError(str(err)) from None
        adaptation = timing.pop("adaptation", {})  # arrays: kept apart from the timing
        if predictive:
            predictive_start = time.perf_counter()
            add_log_likelihood(tree, fitted.model)
            phases["log_likelihood_s"] = time.perf_counter() - predictive_start
            # pm.sample_posterior_predictive's draws, in one call compiled once a model
            # (the model's Potentials, prior terms and the steady-row likelihood, do not
            # enter predictive draws given posterior draws)
            add_posterior_predictive(tree, fitted.model, seed)
            timing["predictive_s"] = time.perf_counter() - predictive_start
        summary_start = time.perf_counter()
        summary = summarize(tree, reported_names(spec, tree), ci_prob=ci_prob)
        # pandas-free, but only a pooled fit needs it
        from .pooling.report import run_summaries

        runs = run_summaries(spec, tree, ci_prob)
        # the runs' values count in the verdict (their ESS and R-hat) as every parameter's
        diag = diagnostics(tree, {**summary, **{f"{name}[{run}]": s for run, by_name in
                                                runs.items() for name, s in by_name.items()}})
        phases["summary_s"] = time.perf_counter() - summary_start
        conditions_start = time.perf_counter()
        reporting = report_conditions(spec, tree, datasets, at, ci_prob)
        adequacy_start = time.perf_counter()
        adequacy, residuals = assess(spec, tree["posterior"])
        timing = {"wall_s": time.perf_counter() - start, **timing, **phases,
                  "conditions_s": adequacy_start - conditions_start,
                  "adequacy_s": time.perf_counter() - adequacy_start}
        return FitResult(spec=spec, tree=tree, summary=summary, diagnostics=diag, engine=engine,
                         ci_prob=ci_prob, timing=timing,
                         inputs=[str(ds.path) for ds in datasets], adequacy=adequacy,
                         residuals=residuals, ignored=ignored_columns(datasets),
                         assumed=assumed_columns(datasets), conditions=reporting,
                         runs=runs, adaptation=adaptation)


def _adaptation(result) -> dict:
    """The adaptation a ``warm_start`` offers (empty where it holds none)."""
    if not isinstance(result, FitResult):
        raise ValueError(f"warm_start: expected an earlier fit's FitResult, got "
                         f"{type(result).__name__}")
    return result.adaptation


def reported_names(spec, tree) -> list:
    """The table's parameters: the model's, each followed by the product K·parameter
    that the model samples for it (``q_b`` = K·b, ``q_s`` = K·βs...) when that is not
    reported already: the data identify the product, K·b and K·βs included."""
    names = []
    for name in spec.parameters:
        names.append(name)
        product = PRODUCTS.get(name)
        if product and product in tree["posterior"] and product not in spec.parameters:
            names.append(product)
    return names


def posterior_values(spec, tree) -> dict:
    """``{name: draws}`` of every scalar posterior variable (chains concatenated),
    with the fixed parameters as floats."""
    post = tree["posterior"]
    values = {name: np.asarray(post[name]).reshape(-1) for name in post.data_vars
              if post[name].ndim == 2}
    return {**values, **{k: float(v) for k, v in spec.fixed.items()}}


def report_conditions(spec, tree, datasets, at, ci_prob) -> dict:
    """The conditions of each level, the quantities at ``at``, α and V_c
    (:func:`.conditions.report`) for a fitted model."""
    frames = frames_by_kind(datasets)
    rows = conditions.row_values(frames, stiffness_N_m=spec.constants.stiffness_N_m)
    return conditions.report(values=posterior_values(spec, tree), names=spec.parameters,
                             held={*spec.parameters, *spec.fixed}, rows=rows,
                             stickslip_frame=frames.get("stickslip"), requested=list(at or []),
                             constants=spec.constants, ci_prob=ci_prob)


#: Decades of stick times below which βs (aging per decade of log t) is reported as
#: weakly identified: the aging is then a slope fitted over a short lever arm.
BETA_S_MIN_DECADES = 1.5


def beta_s_notes(result) -> list:
    """One note per aging rate fitted from stick times spanning under
    :data:`BETA_S_MIN_DECADES` decades (column ``beta_s``, slider ``beta_s_slider``).

    Stick times are the rows' ``t_stick_s`` where given, else ``(F_max − F_min)/(kV)``.
    """
    spec, notes = result.spec, []
    for block, name in (("obs_stickslip", "beta_s"), ("obs_slider_stickslip", "beta_s_slider")):
        f = spec.observed.get(block)
        if f is None or name not in spec.parameters:
            continue
        if "t_stick_s" in f:
            t = f["t_stick_s"].to_numpy(float)
        else:
            k = (f["stiffness_N_m"].to_numpy(float) if "stiffness_N_m" in f
                 else spec.constants.stiffness_N_m)
            t = ((f["force_max_N"] - f["force_min_N"]).to_numpy(float)
                 / (k * f["velocity_um_s"].to_numpy(float) * 1e-6))
        t = t[np.isfinite(t) & (t > 0)]
        if t.size < 2:
            continue
        decades = float(np.log10(t.max() / t.min()))
        if decades < BETA_S_MIN_DECADES:
            notes.append(f"{name} is weakly identified: the stick times span {decades:.1f} "
                         f"decades (under {BETA_S_MIN_DECADES:g})")
    return notes


def json_parameters(result: FitResult) -> dict:
    """The summary under the model's names and, for a level whose name claims a
    reference its data never saw, also under the plain name it is reported as
    (``mu_d`` beside ``mu_d_ref`` for a column at one velocity; the old key is kept
    for one version, see docs/formats.md)."""
    out = dict(result.summary)
    for name, what in result.conditions.get("parameter_conditions", {}).items():
        if what["reads_as"] != name and name in out:
            out[what["reads_as"]] = out[name]
    return out


def result_json(result: FitResult) -> dict:
    """The JSON object of DESIGN.md §6 for a fit (with ``runs`` and ``pooling``, §8,
    for a pooled one)."""
    # only a pooled fit reports it (models.scenes is imported already)
    from .pooling.report import pooled_json

    reporting = result.conditions
    return {
        "scene": result.spec.scenes,
        "engine": result.engine,
        "ci_prob": result.ci_prob,
        "parameters": json_parameters(result),
        **({"parameter_conditions": reporting["parameter_conditions"]}
           if reporting.get("parameter_conditions") else {}),
        **({"at": reporting["at"]} if reporting.get("at") else {}),
        **({"derived": reporting["derived"]} if reporting.get("derived") else {}),
        "diagnostics": result.diagnostics,
        "adequacy": {k: result.adequacy[k] for k in ("ok", "checks", "verdict")
                     if k in result.adequacy},
        "fixed": result.spec.fixed,
        "priors": {k: str(v) for k, v in result.spec.priors.items()},
        "constants": result.spec.constants.as_dict(),
        "timing": {k: round(v, 3) for k, v in result.timing.items()},
        "inputs": result.inputs,
        **({"assumed": result.assumed} if result.assumed else {}),
        **({"ignored_columns": result.ignored} if result.ignored else {}),
        **({"notes": notes} if (notes := beta_s_notes(result)) else {}),
        **({"runs": result.runs, "pooling": pooled_json(result.spec)} if result.runs else {}),
    }


def ignored_columns(datasets) -> dict:
    """``{FILE: [column, ...]}`` of the columns each file holds and the model does
    not use (DESIGN.md §6 ``ignored_columns``); files without any are left out."""
    return {str(ds.path): list(ds.ignored) for ds in datasets if getattr(ds, "ignored", ())}


def assumed_columns(datasets) -> dict:
    """``{FILE: [assumption, ...]}`` for the optional columns a file lacks."""
    # pandas-bearing: imported here, not at the top (module docstring)
    from .loading import assumptions

    out = {str(ds.path): assumptions(ds) for ds in datasets}
    return {k: v for k, v in out.items() if v}


def input_note(datasets) -> str | None:
    """One note line for stderr: ignored columns and how unusual files were read."""
    parts = []
    for ds in datasets:
        what = ([f"ignored columns {', '.join(ds.ignored)}"] if getattr(ds, "ignored", ())
                else []) + list(getattr(ds, "notes", ()))
        if what:
            parts.append(f"{ds.path}: {'; '.join(what)}")
    return f"janssen: note: {' | '.join(parts)}" if parts else None


def write_outputs(result: FitResult, out_dir) -> None:
    """Posterior (netCDF), summary CSV (and ``runs.csv`` of a pooled fit), JSON and
    figures, all or nothing."""
    # pandas-bearing: imported here, not at the top (module docstring)
    import pandas as pd

    from .figures import fit_figures  # reads trace files (.events): pandas-bearing too

    with atomic_directory(out_dir) as tmp:
        result.tree.to_netcdf(tmp / "posterior.nc")
        pd.DataFrame(result.summary).T.rename_axis("parameter").to_csv(tmp / "summary.csv")
        if result.runs:  # a pooled fit: one row per run and pooled parameter
            pd.DataFrame([{"run": run, "parameter": name, **s}
                          for run, by_name in result.runs.items()
                          for name, s in by_name.items()]).to_csv(tmp / "runs.csv", index=False)
        (tmp / "fit.json").write_text(json.dumps(result_json(result), indent=2) + "\n")
        fit_figures(result, tmp)


def check_budget(*, draws, tune, chains, ci_prob):
    """Refuse a sampling budget that cannot work (one line, exit 2)."""
    for name, value in (("draws", draws), ("chains", chains)):
        if value < 1:
            raise UsageError(f"--{name} must be at least 1")
    if tune is not None and tune < 0:
        raise UsageError("--tune must be non-negative")
    if not 0 < ci_prob < 1:
        raise UsageError("--ci-prob must be between 0 and 1")


#: Columns that make a record a slider on a spring (a record with a normal load and
#: no height is a slider, DESIGN.md §3); ``--set NAME=VALUE`` may give them.
SLIDER_SETUP = ("stiffness_N_m", "normal_load_N")


def declared_setup(settings) -> dict:
    """``{stiffness_N_m, normal_load_N, velocity_um_s}`` given by ``--set``: the
    slider's set-up, and a record's drive velocity.

    ``stiffness_N_m`` and ``normal_load_N`` are also constants (the column's probe
    stiffness, the bead slider's load); given explicitly they declare a trace or
    event file without a height to be a slider on a spring (:func:`load_inputs`).
    ``velocity_um_s`` is the drive velocity of a record without that column.
    """
    _, changes = split_settings(settings or [], [*DEFAULT_PRIORS, *PRODUCTS.values()],
                                setup=RECORD_SETUP)
    return {k: float(v) for k, v in changes.items() if k in (*SLIDER_SETUP, *RECORD_SETUP)}


def _slider_setup(path, frame, setup):
    """The spring's k and the normal load of a slider file: its columns, else ``--set``."""
    values = {}
    for name in SLIDER_SETUP:
        if name in frame:
            values[name] = float(frame[name].iloc[0])
        elif name in setup:
            values[name] = setup[name]
        else:
            raise InputError(f"a slider record (normal_load_N, no height_mm) needs {name}: "
                             f"give the column or --set {name}=VALUE", file=path, column=name)
    return values


def _is_slider(path, frame, setup) -> bool:
    """A record with a normal load (column or ``--set``) and no height is a slider."""
    load = "normal_load_N" in frame or "normal_load_N" in setup
    if load and "height_mm" in frame:
        raise InputError("the record has both height_mm (a column) and a normal load (a "
                         "slider); drop one", file=path,
                         column="normal_load_N" if "normal_load_N" in frame else "height_mm")
    return load


def slider_dataset(path, table, setup):
    """A trace, or a stick-slip event file, of a slider on a spring as a
    ``slider_stickslip`` dataset (one row per complete cycle, as for a column:
    :func:`.events.trace_dataset`). A record that is not clean stick-slip at
    ``kV`` (the near-inertial regime: the force rises slower than ``kV`` and the
    drops are rounded) is refused: the quasi-static model does not describe it."""
    # pandas-bearing: imported here, not at the top (module docstring)
    from .events import reduce_trace, trace_dataset
    from .loading import Dataset, dataset_from_table

    values = _slider_setup(path, table.frame, setup)
    declared = [n for n in SLIDER_SETUP if n not in table.frame]
    if table.spec.kind == "trace":
        constants = PAPER.with_values(stiffness_N_m=values["stiffness_N_m"])
        velocity = setup.get("velocity_um_s")
        result, _, _ = reduce_trace(path, velocity_um_s=velocity, constants=constants,
                                    table=table)
        if result.summary.get("clean_stick_slip") is False:
            raise InputError(f"{result.summary['verdict']}; the slider stick-slip model "
                             "(the spring loads at kV until F_N µs(t)) does not describe "
                             "this record (near the inertial regime?): not fitted", file=path)
        ds = trace_dataset(path, velocity_um_s=velocity, table=table, constants=constants)
        # ds.frame keeps the cycles' numbers (.events): the AR(1) scatter's links
        frame = ds.frame.drop(columns=["height_mm"], errors="ignore")
        base = ds
    else:
        base = dataset_from_table(table)
        frame = base.frame
    frame = frame.assign(**values)
    note = (f"slider on a spring ({', '.join(f'{n}={values[n]:g}' for n in declared)} "
            "from --set)") if declared else "slider on a spring"
    return Dataset(path=Path(path), scene="slider_stickslip", kind="slider_stickslip",
                   frame=frame.reset_index(drop=True), rows=base.rows,
                   ignored=base.ignored, notes=(*base.notes, note),
                   given=(*base.given, *SLIDER_SETUP))


def load_inputs(files, *, setup=None) -> list:
    """Datasets from CSV files; raw force records (traces) are reduced to their
    slip events or steady mean first (:func:`.events.trace_dataset`).

    ``setup``: the slider set-up given by ``--set`` (:func:`declared_setup`). A
    trace or stick-slip file with a normal load (its own column or ``--set
    normal_load_N``) and no height is a slider on a spring (:func:`slider_dataset`);
    one with neither is a granular column (at the assumed height, stated in the
    report). ``setup["velocity_um_s"]`` (``--set velocity_um_s``) is the drive
    velocity of the records without that column.
    """
    # pandas-bearing: imported here, not at the top (module docstring)
    from .events import trace_dataset
    from .loading import dataset_from_table
    from .reading import read_table

    setup = dict(setup or {})
    datasets, records = [], 0
    for f in files or default_paths():
        table = read_table(f)  # each file is read once
        kind = table.spec.kind
        records += kind == "trace"
        if kind in ("trace", "stickslip") and _is_slider(f, table.frame, setup):
            datasets.append(slider_dataset(f, table, setup))
        elif kind == "trace":
            datasets.append(trace_dataset(f, velocity_um_s=setup.get("velocity_um_s"),
                                          table=table))
        else:
            datasets.append(dataset_from_table(table))
    if "velocity_um_s" in setup and not records:
        raise UsageError("--set velocity_um_s: the drive velocity of a force record (time_s, "
                         "force_N) without that column; none of the files is a record")
    return datasets


def check_conditions(datasets, requested, fixed, constants) -> None:
    """Refuse ``--at`` conditions at which this model reports nothing (exit 2,
    before sampling; :func:`.conditions.check_at`)."""
    if not requested:
        return
    try:
        held = {*held_parameters(datasets), *fixed}
    except ValueError as err:
        raise UsageError(str(err)) from None
    rows = conditions.row_values(frames_by_kind(datasets),
                                 stiffness_N_m=constants.stiffness_N_m)
    conditions.check_at(requested, held, rows, constants)


def check_report(datasets, *, settings=(), prior_texts=()) -> dict:
    """What ``janssen check`` reports: files, scenes, the parameters and their priors.

    Parameters
    ----------
    datasets : list of Dataset
    settings, prior_texts : iterable of str
        ``--set NAME=VALUE`` and ``--prior NAME=DIST`` texts.

    Returns
    -------
    dict
        ``files``, ``scene``, ``parameters`` (each with its prior and why, or the
        value it is fixed at), ``constants``, and ``k_prior``, ``assumed``,
        ``ignored_columns`` where they apply (the JSON of ``check --json``).

    Raises
    ------
    UsageError
        A ``--set`` of a name the model does not hold, or of a parameter and its
        product together.
    """
    fixed, constants = parse_settings(settings, PAPER, setup=RECORD_SETUP)
    # The K-prior rule (models.priors.k_prior_defaults): say which default applied.
    kinds = [ds.kind for ds in datasets]
    priors = {**k_prior_defaults(kinds), **parse_priors(prior_texts)}
    held = held_parameters(datasets)
    products = fixable_products(datasets, held)
    unknown = set(fixed) - set(held) - set(products)
    if unknown:
        raise UsageError(f"--set {', '.join(sorted(unknown))}: not a parameter of this "
                         f"model (it holds {', '.join(held)})")
    for product, name in products.items():
        if product in fixed and name in fixed:
            raise UsageError(f"--set {name} and --set {product} (= K·{name}): give one")
    rows = []
    for name in held:
        if name in fixed:
            rows.append({"name": name, "fixed": fixed[name]})
            continue
        if PRODUCTS.get(name) in fixed:
            rows.append({"name": name, "fixed_product": PRODUCTS[name],
                         "fixed": fixed[PRODUCTS[name]]})
            continue
        entry = {"name": name, "prior": str(prior_for(name, priors)),
                 "why": RATIONALE.get(name, "")}
        if name in PRODUCTS and "K" in held:
            entry["sampled_as"] = f"{PRODUCTS[name]} = K·{name}"
        rows.append(entry)
    assumed, ignored = assumed_columns(datasets), ignored_columns(datasets)
    return {"files": [{"path": str(ds.path), "scene": ds.scene, "kind": ds.kind,
                       "rows": len(ds.frame)} for ds in datasets],
            "scene": sorted({ds.scene for ds in datasets}), "parameters": rows,
            "constants": constants.as_dict(),
            **({"k_prior": k_prior_rule(kinds)} if "K" in held else {}),
            **({"assumed": assumed} if assumed else {}),
            **({"ignored_columns": ignored} if ignored else {})}
