"""The fused stick-slip row loops (issue 16): one Op for a row's continued stick time.

``continued_stick_time_tensor`` and ``peak_gap_tensor`` are one Op each
(:class:`janssen.models.stick_ops.FusedRowsOp`), whose loop evaluates the continuation
and its gradient by the chain rule in closed form. The references here are the same
quantities composed symbolically from the root's Op, ``peak_tensor`` and
``stick.continued_stick_time`` (``continued_stick_time_graph``, ``peak_gap_graph``:
the model's graph before the fused Op), finite differences, and the interpreted loop.
Cost: ~15 s (the symbolic references compile for a few seconds each); the slow
fit comparison ~70 s.
"""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from helpers.checks import check_grad
from janssen.models import PAPER
from janssen.models.stick import (
    FAR_EXCESS,
    SMOOTH_REL,
    Regime,
    continued_rows,
    peak_gap_rows,
    peak_rows,
    solve_peak_gap,
    stick_rows,
)
from janssen.models.stick_ops import (
    continued_stick_time_graph,
    continued_stick_time_tensor,
    peak_gap_graph,
    peak_gap_tensor,
)

ARGS = ("velocity_um_s", "force_min_N", "height_m", "p_s0", "q_s")
#: The paper's column (H = 4.3 R, K µs0 = 1.08 × 0.125, K βs = 1.08 × 0.018) at F_min = 7 N.
COLUMN = {"force_min_N": 7.0, "height_m": 0.077, "p_s0": 1.08 * 0.125, "q_s": 1.08 * 0.018}


def _random_rows(n=400, seed=1):
    """Rows in all three regimes, plus q_s = 0 and α ≥ 1 (q_s = 0.3)."""
    rng = np.random.default_rng(seed)
    rows = {"velocity_um_s": 10 ** rng.uniform(-3, 1.5, n),
            "force_min_N": rng.uniform(5, 8, n), "height_m": rng.uniform(0.03, 0.1, n),
            "p_s0": rng.uniform(0.11, 0.15, n), "q_s": rng.uniform(0.0, 0.04, n)}
    rows["q_s"][:4] = [0.0, 1e-9, 0.3, 0.05]
    return rows


def _transition_velocity():
    """V_c [µm/s] of :data:`COLUMN`: max g = 0, by bisection on log V."""
    lo, hi = -1.0, 1.5
    for _ in range(60):
        mid = (lo + hi) / 2
        gap = solve_peak_gap(velocity_um_s=10 ** mid, **COLUMN)[1]
        lo, hi = (mid, hi) if gap > 0 else (lo, mid)
    return 10 ** lo


def _transition_rows():
    """The paper's column at 400 velocities through its transition (V_c ≈ 3.6 µm/s):
    rows far beyond the peak, near it (the smooth continuation, 100 within 5 % of
    V_c) and steady past it."""
    v_c = _transition_velocity()
    v = np.sort(np.concatenate([np.logspace(-1, 1.5, 300),
                                v_c * (1 + np.linspace(-0.05, 0.05, 100))]))
    return {"velocity_um_s": v, **{k: np.full(v.size, x) for k, x in COLUMN.items()}}


def _evaluate(build, rows):
    xs = [pt.dvector(name) for name in ARGS]
    out = build(**dict(zip(ARGS, xs, strict=True)))
    value = out[0] if isinstance(out, tuple) else out
    fn = pytensor.function(xs, [value, *pytensor.grad(value.sum(), xs)])
    result = fn(*(rows[name] for name in ARGS))
    return result[0], np.array(result[1:])


@pytest.fixture(scope="module", params=["random", "transition"])
def rows(request):
    return _random_rows() if request.param == "random" else _transition_rows()


def test_fused_continued_time_equals_the_symbolic_composition(rows):
    """Same regimes; t to 1e-12 of max(t, t_peak) (past the transition t = t_peak·exp(x)
    falls far below t_peak, and both compute it as t_peak + t_peak·expm1(x)); dt/dθ to
    1e-8 of its scale over the rows, in each of the five inputs. The symbolic gradient
    is NaN at q_s = 0 exactly (the curvature vanishes with t_peak at the search floor);
    the fused one is finite there."""
    t_graph, jac_graph = _evaluate(continued_stick_time_graph, rows)
    t, regime, jac = continued_rows(*(rows[name] for name in ARGS))
    _, regime_graph = stick_rows(*(rows[name] for name in ARGS))
    t_peak = peak_rows(rows["velocity_um_s"], rows["height_m"], rows["p_s0"], rows["q_s"])
    assert np.array_equal(regime, regime_graph), "regimes differ"
    miss = np.max(np.abs(t - t_graph) / np.maximum(t_graph, t_peak))
    assert miss < 1e-12, f"continued t off the composition by {miss:.1e} of max(t, t_peak)"
    assert np.all(np.isfinite(jac)), "the fused gradient has a NaN"
    finite = np.all(np.isfinite(jac_graph), axis=0)
    assert finite.sum() >= len(t) - 1, "the composition's gradient is NaN on several rows"
    for j, name in enumerate(ARGS):
        scale = np.max(np.abs(jac_graph[j, finite]))
        off = np.max(np.abs(jac[j, finite] - jac_graph[j, finite])) / scale
        assert off < 1e-8, f"dt/d{name} off the composition by {off:.1e} of its scale"


def test_the_far_shortcut_is_taken_and_gives_the_root():
    """Rows whose root lies beyond (1 + FAR_EXCESS·SMOOTH_REL)·t_peak skip the peak
    search (that is the speed-up) and return the root itself (to rounding), with the
    root's gradient; rows nearer the peak differ from the root (the continuation)."""
    rows = _transition_rows()
    args = [rows[name] for name in ARGS]
    t, regime, jac = continued_rows(*args)
    t_root, _, jac_root = stick_rows(*args, jacobian=True)
    t_peak = peak_rows(rows["velocity_um_s"], rows["height_m"], rows["p_s0"], rows["q_s"])
    stick = regime == Regime.STICK_SLIP
    far = stick & (t_root > (1 + FAR_EXCESS * SMOOTH_REL) * t_peak * (1 + 1e-9))
    near = stick & (t_root < (1 + 3 * SMOOTH_REL) * t_peak)
    assert far.sum() > 50 and near.sum() > 5, f"rows far {far.sum()}, near {near.sum()}"
    assert np.max(np.abs(t[far] / t_root[far] - 1)) < 4e-16
    assert np.array_equal(jac[:, far], jac_root[:, far])
    assert np.min(np.abs(t[near] / t_root[near] - 1)) > 1e-6, "near rows were not continued"


@pytest.mark.parametrize("where", ["far and near the tangency", "past it (steady)"])
def test_fused_continued_gradient_matches_finite_differences(where):
    """Central differences (step 1e-6 relative) agree with the loop's closed-form
    gradient to 1e-6 relative, on rows with a root (far from and near the peak) and on
    steady rows past the transition, where t = t_peak exp(2G/(c δ t_peak))."""
    rows = _transition_rows()
    t, regime, _ = continued_rows(*(rows[name] for name in ARGS))
    t_peak = peak_rows(rows["velocity_um_s"], rows["height_m"], rows["p_s0"], rows["q_s"])
    if where.startswith("far"):
        pick = np.flatnonzero(regime == Regime.STICK_SLIP)[[0, -40, -8, -2]]
    else:  # steady rows still well above the saturation (t > 1e-3 t_peak)
        pick = np.flatnonzero((regime == Regime.STEADY) & (t > 1e-3 * t_peak))[[0, 3, -1]]
    point = {name: rows[name][pick] for name in ARGS}
    check_grad(lambda **kw: continued_stick_time_tensor(**kw)[0], point, rtol=1e-6,
               h_rel=1e-6, h_floor=0.0)


def test_fused_peak_gap_equals_the_symbolic_composition(rows):
    """max g and its envelope gradient: the fused Op is the composition to 1e-13 of the
    forces and 1e-12 of each derivative's scale."""
    gap_graph, jac_graph = _evaluate(peak_gap_graph, rows)
    gap, jac = peak_gap_rows(*(rows[name] for name in ARGS))
    scale = np.max(np.abs(gap_graph))
    assert np.max(np.abs(gap - gap_graph)) < 1e-13 * scale
    _, gap_numpy = solve_peak_gap(**rows)
    assert np.max(np.abs(gap - gap_numpy)) < 1e-13 * scale, "the NumPy max g differs"
    for j, name in enumerate(ARGS):
        off = np.max(np.abs(jac[j] - jac_graph[j])) / np.max(np.abs(jac_graph[j]))
        assert off < 1e-12, f"d max g/d{name} off by {off:.1e} of its scale"


def test_fused_peak_gap_gradient_matches_finite_differences():
    """The envelope theorem's gradient is the derivative of max g: central differences
    (step 1e-5 relative) agree to 1e-6 relative."""
    rows = _transition_rows()
    pick = [0, 150, 300, 399]
    point = {name: rows[name][pick] for name in ARGS}
    check_grad(peak_gap_tensor, point, rtol=1e-6, h_rel=1e-5, h_floor=0.0)


@pytest.mark.parametrize("loop", ["continued", "peak_gap"])
def test_compiled_fused_loops_equal_the_interpreted_ones(loop):
    """Numba's fused loops are Python's: same regimes, values and Jacobians to 1e-12 of
    their scale (2 000 random rows)."""
    rows = _random_rows(2000, seed=5)
    args = [rows[name] for name in ARGS]
    rows_of = continued_rows if loop == "continued" else peak_gap_rows
    fast, slow = rows_of(*args, compiled=True), rows_of(*args, compiled=False)
    if loop == "continued":
        assert np.array_equal(fast[1], slow[1]), "regimes differ"
        fast, slow = (fast[0], fast[2]), (slow[0], slow[2])
    for what, a, b in zip(("value", "jacobian"), fast, slow, strict=True):
        scale = np.max(np.abs(b), axis=-1, keepdims=True)
        off = np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0))
        assert off < 1e-12, f"{loop} {what}: compiled off the interpreted by {off:.1e}"


def test_fused_op_values_and_gradient_equal_its_loop():
    """Through PyTensor (the default Numba backend) the Op returns its loop's numbers
    bit for bit, value and gradient."""
    rows = _random_rows(200, seed=7)
    t, jac = _evaluate(continued_stick_time_tensor, rows)
    t_loop, _, jac_loop = continued_rows(*(rows[name] for name in ARGS))
    assert np.array_equal(t, t_loop) and np.array_equal(jac, jac_loop)
    assert PAPER.stiffness_N_m == 40000.0  # the constants the loop was given


@pytest.mark.slow
def test_fit_with_the_fused_ops_is_the_fit_of_the_composition(monkeypatch):
    """The speed work leaves the posterior of data/stickslip.csv where it was: the
    default fit (seed 0) with the fused Ops and with the symbolic composition the model
    held before (a fresh build of each) agree in every reported mean to within 4
    combined Monte Carlo standard errors, √(mcse₁² + mcse₂²) with mcse = sd/√ESS_bulk
    (the draws themselves differ: the logp differs at 1e-13, and the chains
    decorrelate from the first step a rounding flips). Measured: |Δ| ≤ 2.5 mcse over
    4 seeds. Cost: 72 s beside an SBC run (two fits and the compile of both)."""
    from janssen.data import path as data_path
    from janssen.inference.fitting import fit
    from janssen.inference.loading import load_dataset
    from janssen.models import stick_ops

    datasets = [load_dataset(data_path("stickslip.csv"))]
    fused = fit(datasets, predictive=False).summary
    monkeypatch.setattr(stick_ops, "continued_stick_time_tensor",
                        stick_ops.continued_stick_time_graph)
    monkeypatch.setattr(stick_ops, "peak_gap_tensor", stick_ops.peak_gap_graph)
    composed = fit(datasets, predictive=False).summary
    for name, a in fused.items():
        b = composed[name]
        mcse = np.hypot(a["sd"] / np.sqrt(a["ess_bulk"]), b["sd"] / np.sqrt(b["ess_bulk"]))
        off = abs(a["mean"] - b["mean"]) / mcse
        assert off <= 4.0, (f"{name}: fused mean {a['mean']:.6g}, composition "
                            f"{b['mean']:.6g}: {off:.1f} Monte Carlo errors apart")
        assert abs(a["sd"] / b["sd"] - 1) < 0.15, f"{name}: sd {a['sd']:.3g} vs {b['sd']:.3g}"
