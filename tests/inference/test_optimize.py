"""inference/optimize.py: BFGS in NumPy, against known minima and SciPy's BFGS."""

import subprocess
import sys

import numpy as np
import pytest
from janssen.inference.optimize import minimize_bfgs
from scipy.optimize import minimize, rosen, rosen_der


def _rosenbrock(x):
    return rosen(x), rosen_der(x)


@pytest.mark.parametrize("d", [2, 5, 8])
def test_rosenbrock_minimum_is_found_from_the_classic_start(d):
    x0 = np.where(np.arange(d) % 2 == 0, -1.2, 1.0)
    r = minimize_bfgs(_rosenbrock, x0)
    assert r.success, r
    err = np.abs(r.x - 1.0).max()
    assert err < 1e-6, f"d = {d}: off the minimum (1, …, 1) by {err:.2e} after {r.nit} iterations"
    assert r.nfev < 300, f"d = {d}: {r.nfev} evaluations (SciPy's BFGS needs 40–90 here)"


def test_quadratic_gives_its_minimum_and_inverse_hessian():
    A = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    b = np.array([1.0, 2.0, 3.0])
    r = minimize_bfgs(lambda x: (0.5 * x @ A @ x - b @ x, A @ x - b), np.zeros(3))
    assert r.success
    np.testing.assert_allclose(r.x, np.linalg.solve(A, b), atol=1e-7)
    # BFGS's inverse-Hessian estimate: the Laplace engine scales its finite differences by it
    np.testing.assert_allclose(r.hess_inv, np.linalg.inv(A), atol=5e-3)


def test_same_minimum_as_scipy_on_a_badly_scaled_problem():
    """Scales 1e-4 … 1e2 apart, as a posterior's unconstrained variables are."""
    scales = np.array([1e-4, 1e-2, 1.0, 1e2])
    centre = np.array([0.3, -2.0, 1.0, 5.0])

    def f(x):
        z = (x - centre) / scales
        a = np.abs(z)  # log cosh z, without cosh's overflow at the line search's far trials
        return float(np.sum(a + np.log1p(np.exp(-2 * a)) - np.log(2))), np.tanh(z) / scales

    x0 = centre + 3 * scales
    ours = minimize_bfgs(f, x0)
    theirs = minimize(f, x0, jac=True, method="BFGS", options={"gtol": 1e-6})
    miss = np.abs(ours.x - centre) / scales
    assert miss.max() < 1e-4, f"off the minimum by {miss.max():.1e} of each scale"
    assert np.abs(ours.x - theirs.x).max() <= np.abs(theirs.x - centre).max() + 1e-8


def test_start_at_the_minimum_returns_at_once():
    r = minimize_bfgs(lambda x: (float(x @ x), 2 * x), np.zeros(3))
    assert r.success and r.nit == 0 and r.nfev == 1, r


def test_a_step_out_of_the_support_is_shortened_not_taken():
    """f = x − log x for x > 0 (minimum at 1), infinite elsewhere. From x = 30 the
    line search's trials overshoot into x ≤ 0; those trials are cut back, never
    accepted. From x = 0.01 (slope −99, at the support's edge) it recovers too."""
    seen = []

    def f(x):
        seen.append(float(x[0]))
        if x[0] <= 0:
            return np.inf, np.zeros(1)
        return float(x[0] - np.log(x[0])), np.array([1 - 1 / x[0]])

    for x0 in (30.0, 0.01):
        seen.clear()
        r = minimize_bfgs(f, np.array([x0]))
        assert r.success and abs(r.x[0] - 1) < 1e-6, (x0, r)
        if x0 == 30.0:
            assert min(seen) <= 0, f"no trial left the support: {seen}"


def test_non_finite_start_is_refused():
    with pytest.raises(ValueError, match="not finite"):
        minimize_bfgs(lambda x: (np.nan, np.zeros(1)), np.zeros(1))


def test_iterations_run_out_without_success():
    x0 = np.array([-1.2, 1.0])
    r = minimize_bfgs(_rosenbrock, x0, max_iter=3)
    assert not r.success and r.nit == 3, r


def test_a_fit_does_not_import_scipy_optimize():
    """The reason this module exists: ``scipy.optimize`` costs 0.3–0.4 s of every fit."""
    code = ("import sys\nfrom janssen.inference import cli\n"
            "cli.main(['fit', '--draws', '50', '--tune', '50', '--json'])\n"
            "print('scipy.optimize' in sys.modules, file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr.strip().splitlines()[-1] == "False", proc.stderr[-2000:]
