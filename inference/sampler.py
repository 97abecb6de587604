"""The No-U-Turn sampler on a compiled ``x ↦ (logp, ∇logp)``, lean enough to cost little
more than its gradients.

The ``nuts`` engine (:mod:`.engines`) samples a PyMC model through this module:
the model, its transforms and its compiled log density and gradient are
PyMC's; the trajectory is built here. PyMC's own ``pm.sample`` spends
110–150 µs of Python per gradient evaluation around a 17–85 µs gradient
(measured on this project's column and stick-slip files, ``python
inference/sampler.py``-style timing in docs/speed.md), so
that its sampler, not the model, was most of a fit and of an SBC run.

The algorithm is Stan's (Betancourt, "A Conceptual Introduction to
Hamiltonian Monte Carlo", arXiv:1701.02434, appendix A; Stan's
``base_nuts``): multinomial sampling of the trajectory's points, biased
progressive sampling between a trajectory and its new subtree, uniform
progressive sampling within a subtree, the generalised no-U-turn criterion on
the summed momenta with the extra checks across merged subtrees, and a
divergence where the energy error exceeds :data:`MAX_ENERGY_ERROR`. Tuning is
Stan's too: dual averaging of the step size towards ``target_accept``
(Hoffman & Gelman, JMLR 15 (2014), §3.2; γ = 0.05, t₀ = 10, κ = 0.75) and
windowed estimates of the covariance (the inverse mass matrix) in doubling
slow windows between a fast start and a fast end (:func:`adaptation_windows`);
unlike Stan's, the step-size averaging is not restarted when the metric
changes (see :func:`nuts_chain`).
Each window's estimate is shrunk towards the starting covariance with
``prior_weight`` pseudo-draws: a Laplace covariance warm start (the engine's
default) is thus refined, not thrown away, by a short tuning.

Chains run one after another in this process, each from its own random
generator ``default_rng([seed, chain, ...])``, so the draws of chain ``c`` do
not depend on how many chains run.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_ENERGY_ERROR", "MAX_TREE_DEPTH", "MAX_INITIAL_STEP", "STAN_REGULARISER",
           "STAT_NAMES", "StepSizeAdaptation", "StepSizeSearchError", "adaptation_windows",
           "Metric", "nuts_chain"]

#: Energy error above which a trajectory is divergent (Stan's ``max_deltaH``).
MAX_ENERGY_ERROR = 1000.0
#: Most doublings of a trajectory (2¹⁰ − 1 leapfrog steps at most).
MAX_TREE_DEPTH = 10
#: Stan's regularisation of a window's covariance estimate: shrunk towards this times
#: the unit matrix with 5 pseudo-draws (``(n Σ + 5·1e-3 I)/(n + 5)``).
STAN_REGULARISER = 1e-3
#: The statistics of each transition (``sample_stats``), in the order they are computed.
STAT_NAMES = ("diverging", "tree_depth", "n_steps", "acceptance_rate", "energy", "lp",
              "step_size", "reached_max_treedepth")


class StepSizeAdaptation:
    """Dual averaging of ``log ε`` towards a mean acceptance ``target`` (Hoffman & Gelman §3.2).

    Parameters
    ----------
    step_size : float
        The initial step size; the iterates are shrunk towards ``log(10 ε)``.
    target : float
        Target mean Metropolis acceptance of a trajectory's points.
    """

    GAMMA, T0, KAPPA = 0.05, 10.0, 0.75

    def __init__(self, step_size, target):
        self.target = target
        self.mu = math.log(10.0 * step_size)
        self.count, self.s_bar, self.x_bar = 0, 0.0, 0.0
        self.step_size = step_size

    def update(self, accept):
        """One tuning iteration with mean acceptance ``accept``; returns the next step size."""
        self.count += 1
        eta = 1.0 / (self.count + self.T0)
        self.s_bar = (1.0 - eta) * self.s_bar + eta * (self.target - min(accept, 1.0))
        x = self.mu - self.s_bar * math.sqrt(self.count) / self.GAMMA
        weight = self.count ** -self.KAPPA
        self.x_bar = (1.0 - weight) * self.x_bar + weight * x
        self.step_size = math.exp(x)
        return self.step_size

    def final(self):
        """The step size to sample with: the averaged iterate."""
        return math.exp(self.x_bar) if self.count else self.step_size


def adaptation_windows(tune, *, init_buffer=75, term_buffer=50, base_window=25):
    """End iterations of the slow (metric) windows of a tuning of ``tune`` iterations.

    Stan's schedule (``stan/mcmc/windowed_adaptation.hpp``): a fast window of
    ``init_buffer`` iterations (step size only), then slow windows of doubling
    length from ``base_window`` (each ending in a new metric) up to a fast end
    window of ``term_buffer``; a window after the first is stretched to the end
    of the slow stretch when the window after it would not fit there (the first
    is never stretched). A tuning too short for the three stages is split
    15 % / 75 % / 10 % (truncated, as Stan's unsigned arithmetic does); fewer
    than 20 iterations adapt the step size only.
    ``tests/inference/test_sampler.py`` runs Stan's iteration-by-iteration rule
    for every tune in 0–2999 and compares.

    Returns
    -------
    list of (int, int)
        Each slow window's first iteration and its end (exclusive), 0-based.
    """
    if tune < 20:
        return []
    if init_buffer + term_buffer + base_window > tune:
        init_buffer, term_buffer = int(0.15 * tune), int(0.1 * tune)
        base_window = tune - init_buffer - term_buffer
    last = tune - term_buffer
    windows, size = [(init_buffer, init_buffer + base_window)], base_window
    while windows[-1][1] < last:
        start = windows[-1][1]
        size *= 2
        end = start + size
        if end + 2 * size > last:  # the window after this one would not fit: stretch
            end = last
        windows.append((start, end))
    return windows


@dataclass
class Metric:
    """The Euclidean metric: inverse mass matrix ``Σ`` (dense ``(d, d)`` or diagonal ``(d,)``).

    Momenta are drawn as ``p ~ N(0, Σ⁻¹)`` and the velocity is ``Σ p``; the
    kinetic energy is ``p·Σp / 2``.
    """

    inverse_mass: np.ndarray

    def __post_init__(self):
        cov = np.asarray(self.inverse_mass, float)
        self.dense = cov.ndim == 2
        self.inverse_mass = cov
        if self.dense:
            # p = C⁻ᵀ z for Σ = C Cᵀ has covariance Σ⁻¹; the inverse is formed once.
            self._draw = np.linalg.inv(np.linalg.cholesky(cov)).T
        else:
            self._draw = 1.0 / np.sqrt(cov)

    def velocity(self, p):
        return self.inverse_mass.dot(p) if self.dense else self.inverse_mass * p

    def momentum(self, rng):
        z = rng.standard_normal(len(self.inverse_mass))
        return self._draw.dot(z) if self.dense else self._draw * z


def _logaddexp(a, b):
    """``log(exp(a) + exp(b))`` of two floats, as ``numpy.logaddexp`` computes it (to the
    bit: the same libm calls), without its ~1 µs of array dispatch a call."""
    if a == b:
        return a + _LOG2
    d = a - b
    if d > 0:
        return a + math.log1p(math.exp(-d))
    if d <= 0:
        return b + math.log1p(math.exp(d))
    return d  # NaN


_LOG2 = math.log(2.0)


def _criterion(v_minus, v_plus, rho):
    """The generalised no-U-turn criterion holds: both ends still move along ``rho``.

    Stan's extra checks across two merged halves (each half's summed momenta plus the
    other's nearest momentum, against the velocities at its ends) repeat this check
    exactly where both halves are single points ``(p₁, v₁)`` and ``(p₂, v₂)``: each
    is ``ρ = p₁ + p₂`` (IEEE addition commutes) against ``v₁`` and ``v₂``. The tree
    skips them there, on half of its merges, with the same outcome to the bit.
    """
    # ndarray.dot, not @: half the dispatch cost on these short vectors (~1.2 against
    # ~2.2 µs a product), the same BLAS call
    return v_plus.dot(rho) > 0.0 and v_minus.dot(rho) > 0.0


class _Trajectory:
    """One NUTS transition's tree building, for a fixed step size and metric.

    The hot loop of a fit (one :meth:`_leaf` per gradient) is written for the
    interpreter: the metric's product is a bound method, the step and half step of
    each direction are 0-d arrays made once (a Python float times an array costs
    ~0.3 µs more: NumPy converts it at each product, to the same float64), and
    :func:`_criterion` is written out in :meth:`build`. Every product and sum is the
    one the textbook form computes, in the same order: the trajectories are the
    same to the bit.
    """

    __slots__ = ("f", "velocity", "rng", "h0", "n_leapfrog", "sum_accept", "divergent")

    def __init__(self, f, metric, rng, h0):
        self.f, self.rng, self.h0 = f, rng, h0
        self.velocity = metric.inverse_mass.dot if metric.dense \
            else metric.inverse_mass.__mul__
        self.n_leapfrog, self.sum_accept, self.divergent = 0, 0.0, False

    def leapfrog(self, state, step):
        """One leapfrog step from ``state = (x, p, v, logp, grad)`` with ``step`` (an item of
        :func:`_leapfrog_steps`); the new state and energy."""
        x, p, _, _, g = state
        eps, half = step
        p_half = p + half * g
        x_new = x + eps * self.velocity(p_half)
        lp, g_new = self.f(x_new)
        p_new = p_half + half * g_new
        v_new = self.velocity(p_new)
        energy = 0.5 * float(p_new.dot(v_new)) - float(lp)
        return (x_new, p_new, v_new, lp, g_new), energy

    def _leaf(self, state, step):
        """A subtree of one leapfrog step (:meth:`build` at depth 0)."""
        new, energy = self.leapfrog(state, step)
        self.n_leapfrog += 1
        if not math.isfinite(energy):
            energy = math.inf
        log_w = self.h0 - energy
        self.sum_accept += 1.0 if log_w > 0 else math.exp(log_w)
        p, v = new[1], new[2]
        if -log_w > MAX_ENERGY_ERROR:
            self.divergent = True
            return (False, new, new, -math.inf, p, p, v, p, v)
        return (True, new, new, log_w, p, p, v, p, v)

    def build(self, state, depth, step):
        """A subtree of ``2**depth`` steps from ``state`` (``step``: the direction's item of
        :func:`_leapfrog_steps`).

        Returns ``(valid, end, proposal, log_weight, rho, p_begin, v_begin, p_end,
        v_end)``: whether no divergence or U-turn ended it, its far end state, the
        point it proposes, the log of its summed weights ``exp(H0 − H)``, its summed
        momenta, and the momenta and velocities at its near and far ends.
        """
        if depth == 0:
            return self._leaf(state, step)
        first = self._leaf(state, step) if depth == 1 else self.build(state, depth - 1, step)
        if not first[0]:
            return first
        _, mid, prop_first, lw_first, rho_first, p_beg, v_beg, p_first_end, v_first_end = first
        second = self._leaf(mid, step) if depth == 1 else self.build(mid, depth - 1, step)
        if not second[0]:
            return second
        _, end, prop_second, lw_second, rho_second, p_second_beg, v_second_beg, p_end, v_end = \
            second
        log_w = _logaddexp(lw_first, lw_second)
        # Uniform progressive sampling within a subtree: the second half's proposal
        # with the probability of its share of the weight.
        proposal = prop_second if math.log(self.rng.random()) < lw_second - log_w \
            else prop_first
        rho = rho_first + rho_second
        # the generalised criterion (_criterion) across the whole subtree and, Stan's
        # extra checks, across each half joined to the other's nearest point
        if not (v_end.dot(rho) > 0.0 and v_beg.dot(rho) > 0.0):
            return (False, end, proposal, log_w, rho, p_beg, v_beg, p_end, v_end)
        if depth == 1:  # two points: the extra checks are this one (_criterion)
            return (True, end, proposal, log_w, rho, p_beg, v_beg, p_end, v_end)
        rho_extra = rho_first + p_second_beg
        valid = v_second_beg.dot(rho_extra) > 0.0 and v_beg.dot(rho_extra) > 0.0
        if valid:
            rho_extra = rho_second + p_first_end
            valid = v_end.dot(rho_extra) > 0.0 and v_first_end.dot(rho_extra) > 0.0
        return (valid, end, proposal, log_w, rho, p_beg, v_beg, p_end, v_end)


def _leapfrog_steps(eps):
    """``(forward, backward)``: each ``(ε·direction, ε·direction/2)`` as 0-d arrays."""
    return tuple((np.array(d * eps), np.array(0.5 * (d * eps))) for d in (1.0, -1.0))


def _transition(f, state, metric, eps, rng, max_depth, steps=None):
    """One NUTS transition from ``state``: the new state and its statistics (a tuple in
    the order of :data:`STAT_NAMES`). ``steps``: :func:`_leapfrog_steps` of ``eps``, where
    the caller keeps it."""
    x, _, _, lp, g = state
    p = metric.momentum(rng)
    v = metric.velocity(p)
    start = (x, p, v, lp, g)
    h0 = 0.5 * float(p.dot(v)) - float(lp)
    tr = _Trajectory(f, metric, rng, h0)
    step_forward, step_backward = _leapfrog_steps(eps) if steps is None else steps
    forward = backward = start
    sample = start
    rho = p.copy()
    log_w = 0.0  # log exp(H0 − H0)
    # momenta and velocities at the far and near ends of the forward and backward halves
    p_ff = p_fb = p_bf = p_bb = p
    v_ff = v_fb = v_bf = v_bb = v
    depth = 0
    while depth < max_depth:
        if rng.random() > 0.5:  # extend forward: the old trajectory is the backward part
            p_bf, v_bf, rho_b = p_ff, v_ff, rho
            valid, forward, proposal, lw_sub, rho_f, p_fb, v_fb, p_ff, v_ff = \
                tr.build(forward, depth, step_forward)
        else:  # extend backward: the old trajectory is the forward part
            p_fb, v_fb, rho_f = p_bb, v_bb, rho
            valid, backward, proposal, lw_sub, rho_b, p_bf, v_bf, p_bb, v_bb = \
                tr.build(backward, depth, step_backward)
        if not valid:
            break
        depth += 1
        # Biased progressive sampling: the new subtree's proposal with the ratio of its
        # weight to the old trajectory's (capped at 1).
        if lw_sub > log_w or math.log(rng.random()) < lw_sub - log_w:
            sample = proposal
        log_w = _logaddexp(log_w, lw_sub)
        rho = rho_b + rho_f
        if not (_criterion(v_bb, v_ff, rho)
                and (depth == 1  # a point and a point: the extra checks are this one
                     or (_criterion(v_bb, v_fb, rho_b + p_fb)
                         and _criterion(v_bf, v_ff, rho_f + p_bf)))):
            break
    x_s, p_s, v_s, lp_s, _ = sample
    return sample, (tr.divergent, depth, tr.n_leapfrog, tr.sum_accept / max(tr.n_leapfrog, 1),
                    0.5 * float(p_s.dot(v_s)) - float(lp_s), float(lp_s), eps,
                    depth >= max_depth)


class StepSizeSearchError(RuntimeError):
    """The initial step-size search found no step whose acceptance crosses 0.8.

    Stan's ``init_stepsize`` raises in the same two cases: the step grew past
    :data:`MAX_INITIAL_STEP` with every leapfrog still accepted ("posterior is
    improper"), or it shrank to 0 with none accepted (a density not continuous
    at the start, or a non-finite gradient there). ``step_size`` is where it
    stopped.
    """

    def __init__(self, step_size, message):
        super().__init__(message)
        self.step_size = step_size


#: Step size past which the initial search gives up (Stan's 1e7).
MAX_INITIAL_STEP = 1e7


def _initial_step_size(f, state, metric, rng, eps=1.0):
    """Stan's heuristic: double or halve ``eps`` until one leapfrog's acceptance crosses 0.8.

    One momentum draw serves every trial (Stan draws a new one at each). Raises
    :class:`StepSizeSearchError` where Stan raises: ``eps`` above
    :data:`MAX_INITIAL_STEP` or down to 0 (about 1075 halvings) without crossing.
    """
    x, _, _, lp, g = state
    p = metric.momentum(rng)
    v = metric.velocity(p)
    h0 = 0.5 * float(p.dot(v)) - float(lp)
    tr = _Trajectory(f, metric, rng, h0)

    def log_accept(e):
        _, energy = tr.leapfrog((x, p, v, lp, g), _leapfrog_steps(e)[0])
        return h0 - energy if math.isfinite(energy) else -math.inf

    up = log_accept(eps) > math.log(0.8)
    while True:
        eps = eps * 2.0 if up else eps / 2.0
        if eps > MAX_INITIAL_STEP:
            raise StepSizeSearchError(eps, (
                f"no step size up to {MAX_INITIAL_STEP:g} makes a leapfrog step's "
                "acceptance fall below 0.8 at the chain's start: the posterior looks "
                "improper (flat in some direction); check the model's priors"))
        if eps == 0.0:
            raise StepSizeSearchError(eps, (
                "no step size down to 0 gives a leapfrog step an acceptance of 0.8 at "
                "the chain's start: the log density or its gradient is not finite or "
                "not continuous there"))
        if (log_accept(eps) > math.log(0.8)) != up:
            return eps


def _shrunk_covariance(draws, prior_cov, prior_weight, dense):
    """The window's sample covariance shrunk towards ``prior_cov`` with ``prior_weight`` draws."""
    n = len(draws)
    if dense:
        sample = np.cov(draws, rowvar=False) if n > 1 else prior_cov
        cov = (n * sample + prior_weight * prior_cov) / (n + prior_weight)
        return 0.5 * (cov + cov.T)
    sample = np.var(draws, axis=0, ddof=1) if n > 1 else prior_cov
    return (n * sample + prior_weight * prior_cov) / (n + prior_weight)


def nuts_chain(f, x0, *, draws, tune, rng, inverse_mass, prior_weight=10,
               target_accept=0.8, max_depth=MAX_TREE_DEPTH, adapt_metric=True,
               shrink_target=None, step_size=None):
    """One NUTS chain: tuning, then ``draws`` kept draws.

    Parameters
    ----------
    f : callable
        ``x ↦ (logp, ∇logp)`` on the raveled unconstrained vector (float64).
    x0 : ndarray (d,)
        Start; its logp must be finite.
    draws, tune : int
        Kept and tuning iterations.
    rng : numpy.random.Generator
    inverse_mass : ndarray (d,) or (d, d)
        The starting covariance (the metric's inverse mass): diagonal or dense.
    prior_weight : float
        Pseudo-draws of ``shrink_target`` in each window's estimate.
    target_accept : float
        Target of the step-size adaptation.
    max_depth : int
        Most tree doublings.
    adapt_metric : bool
        Whether the tuning re-estimates the covariance (else step size only).
    shrink_target : ndarray, optional
        The covariance each window's estimate is shrunk towards (the shape of
        ``inverse_mass``); default ``inverse_mass``, a start worth trusting (a
        Laplace covariance). For an arbitrary start (the unit matrix) give Stan's
        ``1e-3·I`` (:data:`STAN_REGULARISER`, with a ``prior_weight`` of 5): shrunk
        towards the unit matrix, a variance of 1e-5 with 500 window draws and 10
        pseudo-draws was estimated at 0.02, and the step size fell 1000-fold.
    step_size : float, optional
        The first step size, in place of Stan's search from 1; with ``tune = 0`` the
        step size of every draw.

    Returns
    -------
    X : ndarray (draws, d)
    stats : dict of ndarray (draws,)
        ``diverging``, ``tree_depth``, ``n_steps``, ``acceptance_rate``,
        ``energy``, ``lp``, ``step_size``, ``reached_max_treedepth``.
    info : dict
        ``step_size`` (final), ``inverse_mass`` (final), ``tune_divergences``,
        ``tune_gradients`` (gradient evaluations of the tuning, the initial step-size
        search's not counted), ``tune_s`` and ``draws_s`` (seconds of the two phases),
        ``tune_cpu_s`` and ``draws_cpu_s`` (the process's CPU seconds in them: the figure
        other jobs on the machine distort least).

    Raises
    ------
    ValueError
        The start's log density is not finite.
    StepSizeSearchError
        The initial step-size search did not converge (see the class).
    """
    # a leapfrog step into a region of huge gradients overflows the kinetic energy:
    # that is a divergence (energy inf), not a warning
    with np.errstate(over="ignore", invalid="ignore"):
        return _chain(f, x0, draws=draws, tune=tune, rng=rng, inverse_mass=inverse_mass,
                      prior_weight=prior_weight, target_accept=target_accept,
                      max_depth=max_depth, adapt_metric=adapt_metric,
                      shrink_target=shrink_target, step_size=step_size)


def _chain(f, x0, *, draws, tune, rng, inverse_mass, prior_weight, target_accept, max_depth,
           adapt_metric, shrink_target, step_size):
    x0 = np.ascontiguousarray(x0, dtype=float)
    lp, g = f(x0)
    if not math.isfinite(float(lp)):
        raise ValueError("the chain's start has a non-finite log density")
    metric = Metric(np.array(inverse_mass, float))
    prior_cov = np.asarray(inverse_mass if shrink_target is None else shrink_target, float)
    state = (x0, None, None, lp, np.asarray(g, float))
    if step_size is None:
        step_size = _initial_step_size(f, state, metric, rng)
    adapt = StepSizeAdaptation(step_size, target_accept)
    windows = adaptation_windows(tune) if adapt_metric else []
    ends = {end for _, end in windows}
    window, tune_divergences, tune_gradients = [], 0, 0
    tune_start, tune_cpu = time.perf_counter(), time.process_time()
    for i in range(tune):
        state, st = _transition(f, state, metric, adapt.step_size, rng, max_depth)
        diverging, _, n_steps, acceptance_rate = st[:4]  # STAT_NAMES' first four
        tune_divergences += diverging
        tune_gradients += n_steps
        adapt.update(acceptance_rate)
        if windows and windows[0][0] <= i < windows[-1][1]:
            window.append(state[0])
            if i + 1 in ends:
                metric = Metric(_shrunk_covariance(np.asarray(window), prior_cov, prior_weight,
                                                   metric.dense))
                # The step-size averaging goes on across the change (as PyMC's does), not
                # restarted at 10 ε as Stan's: measured on a 3-d Gaussian (4 seeds, 500
                # tuning steps), a restart before the 50-step fast end left ε at 0.80
                # and 4.6 gradients a draw (acceptance 0.91 for a target of 0.8), going
                # on gave ε = 1.04, 3.0 gradients a draw (acceptance 0.85).
                window = []
    eps = adapt.final() if tune else adapt.step_size
    draws_start, draws_cpu = time.perf_counter(), time.process_time()
    d = len(x0)
    X = np.empty((draws, d))
    rows = []
    steps = _leapfrog_steps(eps)  # one step size for every draw
    for i in range(draws):
        state, st = _transition(f, state, metric, eps, rng, max_depth, steps)
        X[i] = state[0]
        rows.append(st)
    columns = list(zip(*rows, strict=True)) or [()] * len(STAT_NAMES)
    stats = {k: np.asarray(v) for k, v in zip(STAT_NAMES, columns, strict=True)}
    return X, stats, {"step_size": eps, "inverse_mass": metric.inverse_mass,
                      "tune_divergences": int(tune_divergences),
                      "tune_gradients": int(tune_gradients),
                      "tune_s": draws_start - tune_start,
                      "draws_s": time.perf_counter() - draws_start,
                      "tune_cpu_s": draws_cpu - tune_cpu,
                      "draws_cpu_s": time.process_time() - draws_cpu}

