"""The on-disk cache of compiled functions (inference/compile_cache.py) changes no result.

A function loaded from a cache entry must compute what the freshly
compiled one computes, bit for bit (values and gradients of a model's
``logp, ∇logp`` at several points, NUTS draws of a whole ``janssen fit``);
the key must be the same in another process (other hash seed) and differ
when a constant, an input's type or janssen's source changes, but not when
a shared variable's value changes (one entry serves every dataset of a
design, and the function then reads the new value); a corrupt entry or an
unwritable folder must fall back to the ordinary compile.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from helpers import datasets
from janssen.data import DATA_DIR
from janssen.inference import compile_cache
from janssen.inference.loading import load_dataset
from janssen.inference.unconstrained import logp_dlogp, ravel_point, value_layout
from janssen.models.scenes import build_model
from pymc.initial_point import make_initial_point_fn


def _compile(inputs, outputs):
    return compile_cache.compile_function(inputs, outputs)


@pytest.fixture(autouse=True)
def _store_every_graph(monkeypatch):
    """The small graphs here compile faster than the threshold for storing."""
    monkeypatch.setattr(compile_cache, "MIN_REWRITE_S", 0.0)


@pytest.fixture
def cache(tmp_path):
    """The cache on in an empty folder of its own; the session's state afterwards."""
    before = compile_cache.current_directory()
    directory = tmp_path / "graphs"
    compile_cache.enable(directory)
    yield directory
    if before:
        compile_cache.enable(before)
    else:
        compile_cache.disable()


def _counts():
    return dict(compile_cache.statistics())


def _delta(before, key):
    return compile_cache.statistics().get(key, 0) - before.get(key, 0)


def _model(tmp_path):
    return build_model([load_dataset(datasets.column_heights(tmp_path))]).model


def _points(n, d):
    return np.random.default_rng(3).normal(scale=0.4, size=(n, d))


def test_a_cached_logp_and_gradient_equal_the_rewritten_ones(tmp_path, cache):
    model = _model(tmp_path)
    before = _counts()
    fresh = logp_dlogp(model)
    assert _delta(before, "stores") >= 1, f"nothing stored: {compile_cache.statistics()}"
    before = _counts()
    cached = logp_dlogp(model)
    assert _delta(before, "hits") >= 1, f"no hit: {compile_cache.statistics()}"
    for x in _points(5, sum(np.size(v) for v in model.initial_point().values())):
        lp_f, g_f = fresh(x)
        lp_c, g_c = cached(x)
        assert lp_c == lp_f and np.array_equal(g_c, g_f), (
            f"cached logp/grad differ at {x}: logp {lp_c} vs {lp_f}, "
            f"max |Δgrad| {np.max(np.abs(g_c - g_f))}")


def test_the_stick_slip_logp_from_the_cache_is_the_compiled_one(cache):
    """The stick-slip model's logp and gradient (its rows' Ops, pm.Data of no fixed
    length) loaded from an entry equal those of a compile with the cache off, bit for
    bit, at the fits' start and near it; and PyMC's own ``logp_dlogp_function``'s."""
    spec = build_model([load_dataset(DATA_DIR / "stickslip.csv")], observed_as_data=True)
    model = spec.model
    compile_cache.disable()
    reference = logp_dlogp(model)
    pymc_own = model.logp_dlogp_function(ravel_inputs=True)
    compile_cache.enable(cache)
    before = _counts()
    logp_dlogp(model)
    assert _delta(before, "stores") == 1, compile_cache.statistics()
    before = _counts()
    cached = logp_dlogp(model)
    assert _delta(before, "hits") == 1 and _delta(before, "misses") == 0, \
        compile_cache.statistics()
    # the fits' start (the data's initial values, unconstrained) and points near it
    start = make_initial_point_fn(model=model, overrides=spec.initvals, jitter_rvs=set(),
                                  return_transformed=True)(0)
    x0 = ravel_point(start, value_layout(model))
    for x in x0 + 0.05 * _points(5, x0.size):
        lp_r, g_r = reference(x)
        assert np.isfinite(lp_r) and np.isfinite(g_r).all(), f"no finite logp at {x}: {lp_r}"
        for label, fn in (("the cached function", cached), ("PyMC's", pymc_own)):
            lp_c, g_c = fn(x)
            assert lp_c == lp_r and np.array_equal(g_c, g_r), (
                f"logp/grad of {label} differ at {x}: logp {lp_c} vs {lp_r}, "
                f"max |Δgrad| {np.max(np.abs(g_c - g_r))}")


def test_one_entry_serves_new_shared_values_and_reads_them(cache):
    data = pytensor.shared(np.array([1.0, 2.0, 3.0]), name="data", shape=(3,))
    x = pt.dvector("x")
    out = pt.sum(pt.exp(x) * data) + pt.log1p(pt.sum(x ** 2))
    before = _counts()
    f1 = _compile([x], out)
    key_stores = _delta(before, "stores")
    data.set_value(np.array([4.0, -1.0, 0.5]))
    before = _counts()
    f2 = _compile([x], out)
    hits = _delta(before, "hits")
    point = np.array([0.1, -0.2, 0.3])
    expected = np.sum(np.exp(point) * [4.0, -1.0, 0.5]) + np.log1p(np.sum(point ** 2))
    assert key_stores == 1 and hits == 1, f"stores {key_stores}, hits {hits} (want 1, 1)"
    assert np.isclose(f2(point), expected, rtol=1e-14), f"{f2(point)} != {expected}"
    assert f1(point) == f2(point), "the first function does not read the new value"


def test_a_model_at_another_v_ref_is_served_from_the_cache(tmp_path, cache):
    """V_ref enters a model only through its rows' offsets log10(V/V_ref), which are
    data (``Builder.covariate``): the gap's refits at another V_ref rewrite nothing, and
    read the new offsets (the log density moves)."""
    from janssen.models.constants import PAPER

    files = [load_dataset(datasets.column_velocity(tmp_path)),
             load_dataset(datasets.slider(tmp_path))]
    first = build_model(files, column_law="shared").model
    logp_dlogp(first)
    before = _counts()
    other = build_model(files, column_law="shared",
                        constants=PAPER.with_values(v_ref_um_s=100.0)).model
    fn = logp_dlogp(other)
    misses = {k: _delta(before, k) for k in ("misses",)}
    assert _delta(before, "hits") >= 1 and not any(misses.values()), (
        f"misses {misses}, statistics {compile_cache.statistics()}")
    # b_slider ≠ 0 (PyMC's initial point has b = 0, where the offsets do not count)
    x = ravel_point(other.initial_point(), value_layout(other)) + 0.01
    assert fn(x)[0] != logp_dlogp(first)(x)[0], "the offsets at V_ref = 100 were not read"


def test_a_constant_of_another_value_is_another_entry(cache):
    x = pt.dvector("x")
    before = _counts()
    f1 = _compile([x], pt.sum(pt.exp(x) * np.array([1.0, 2.0])))
    f2 = _compile([x], pt.sum(pt.exp(x) * np.array([1.0, 2.5])))
    assert _delta(before, "hits") == 0, "a graph with other constants was served from cache"
    point = np.array([0.3, -0.1])
    assert f2(point) == pytest.approx(np.exp(0.3) + 2.5 * np.exp(-0.1), rel=1e-14)
    assert f1(point) != f2(point)


#: Keys of a model's log density and of a graph with a shared variable, printed by a
#: fresh interpreter (the model's file is the one argument).
_KEYS = """
import sys
import numpy as np, pytensor, pytensor.tensor as pt
from pymc.initial_point import make_initial_point_fn
from pytensor.compile.io import In, SymbolicOutput
from pytensor.compile.mode import get_mode
from janssen.inference import compile_cache as cc
from janssen.inference.loading import load_dataset
from janssen.models.scenes import build_model
model = build_model([load_dataset(sys.argv[1])]).model
ins = [In(v) for v in model.value_vars]
# the model's data (pm.Data: the rows' covariates) are shared inputs, as a compile has them
ins += [pytensor.In(d, value=d.container, implicit=True) for d in model.data_vars]
print(cc.graph_key(ins, [SymbolicOutput(model.logp())], get_mode(None), environment="e"))
x = pt.dvector("x")
d = pytensor.shared(np.ones(3), name="d", shape=(3,))
outs = [SymbolicOutput(pt.sum(pt.exp(x) * d) + np.float64(2.0))]
ins = [In(x), pytensor.In(d, value=d.container, implicit=True)]
print(cc.graph_key(ins, outs, get_mode(None), environment="e"))
"""


def _keys_in_subprocess(path, hash_seed):
    env = {**os.environ, "PYTHONHASHSEED": str(hash_seed)}
    run = subprocess.run([sys.executable, "-c", _KEYS, str(path)], capture_output=True,
                         text=True, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    return tuple(run.stdout.split()[-2:])


def test_the_key_is_the_same_in_another_process(tmp_path):
    path = datasets.column_heights(tmp_path)
    keys = {_keys_in_subprocess(path, seed) for seed in (1, 2, 3)}
    assert len(keys) == 1, f"the key depends on the process: {keys}"


def test_janssens_source_is_part_of_the_key(tmp_path):
    package = tmp_path / "janssen"
    root = compile_cache.Path(compile_cache.__file__).resolve().parents[1]
    for folder in ("models", "inference"):
        shutil.copytree(root / folder, package / folder,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(root / "__init__.py", package / "__init__.py")
    before = compile_cache.environment_key(package)
    assert compile_cache.environment_key(package) == before, "the key is not deterministic"
    friction = package / "models" / "friction.py"
    friction.write_text(friction.read_text() + "\n# an edit\n")
    assert compile_cache.environment_key(package) != before, "an edit of janssen kept the key"


def test_a_corrupt_entry_is_compiled_afresh(cache):
    x = pt.dvector("x")
    out = pt.sum(pt.sin(x) ** 2 + pt.cos(x) * pt.exp(-x))
    _compile([x], out)
    entries = list(cache.glob("*.pkl"))
    assert entries, "nothing was stored"
    for entry in entries:
        entry.write_bytes(entry.read_bytes()[:40])  # a truncated write
    before = _counts()
    f = _compile([x], out)
    point = np.array([0.2, 1.0])
    assert _delta(before, "bad_entries") >= 1, compile_cache.statistics()
    expected = np.sum(np.sin(point) ** 2 + np.cos(point) * np.exp(-point))
    assert f(point) == pytest.approx(expected, rel=1e-14)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into a read-only folder")
def test_an_unwritable_folder_leaves_compiles_as_they_were(tmp_path):
    directory = tmp_path / "ro"
    directory.mkdir()
    directory.chmod(0o500)
    try:
        with compile_cache.enabled(directory):
            x = pt.dvector("x")
            before = _counts()
            f = _compile([x], pt.sum(pt.tanh(x) * pt.exp(x)))
            assert _delta(before, "store_failures") == 1, compile_cache.statistics()
            assert f(np.array([0.5])) == pytest.approx(np.tanh(0.5) * np.exp(0.5), rel=1e-14)
    finally:
        directory.chmod(0o700)


def test_a_failing_write_leaves_compiles_as_they_were(tmp_path, monkeypatch):
    """The store itself failing (a full disk; any user, root too) leaves the compile."""
    def refuse(*args, **kwargs):
        raise OSError(28, "No space left on device")

    with compile_cache.enabled(tmp_path / "full"):
        monkeypatch.setattr(compile_cache, "_store", refuse)
        x = pt.dvector("x")
        before = _counts()
        f = _compile([x], pt.sum(pt.arctan(x) * pt.exp(x)))
        assert _delta(before, "store_failures") == 1, compile_cache.statistics()
        assert f(np.array([0.5])) == pytest.approx(np.arctan(0.5) * np.exp(0.5), rel=1e-14)
    assert not list((tmp_path / "full").glob("*.pkl"))


def test_the_switch_keeps_the_cache_off_and_pytensor_untouched(tmp_path, monkeypatch):
    """Nothing of PyTensor's is replaced: ``pytensor.function`` compiles as PyTensor's own
    whatever the cache's state; ``JANSSEN_COMPILE_CACHE=0`` keeps the cache off."""
    from pytensor.compile.maker import FunctionMaker
    from pytensor.compile.mode import Mode

    with compile_cache.enabled(tmp_path / "a"):
        assert Mode().function_maker is FunctionMaker
        x = pt.dvector("x")
        before = _counts()
        pytensor.function([x], pt.sum(pt.sinh(x) * pt.exp(x)))
        assert not any(_delta(before, k) for k in ("hits", "misses", "stores")), \
            "pytensor.function went through the cache"
    monkeypatch.setenv("JANSSEN_COMPILE_CACHE", "0")
    state = compile_cache.current_directory()
    compile_cache.disable()
    try:
        assert compile_cache.enable(tmp_path / "b") is None
        before = _counts()
        _compile([x], pt.sum(pt.cosh(x)))
        assert _delta(before, "bypassed") == 1, compile_cache.statistics()
    finally:
        if state:
            monkeypatch.delenv("JANSSEN_COMPILE_CACHE")
            compile_cache.enable(state)


def _fit_json(path, cache_dir, switch):
    env = {**os.environ, "JANSSEN_CACHE_DIR": str(cache_dir), "JANSSEN_COMPILE_CACHE": switch}
    run = subprocess.run([sys.executable, "-m", "janssen.inference.cli", "fit", path, "--json",
                          "--draws", "300", "--tune", "200", "--seed", "11"],
                         capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout)


def test_a_fit_from_cached_graphs_is_the_fit_without_them(tmp_path):
    path = datasets.column_heights(tmp_path)
    cache_dir = tmp_path / "cache"
    off = _fit_json(path, cache_dir, "0")
    assert not list(cache_dir.glob("graphs-*/*.pkl")), "the switched-off cache wrote"
    first = _fit_json(path, cache_dir, "1")
    stored = list(cache_dir.glob("graphs-*/*.pkl"))
    second = _fit_json(path, cache_dir, "1")
    assert stored, "the first run stored no graph"
    for name, row in off["parameters"].items():
        for run, label in ((first, "storing"), (second, "from the cache")):
            got = run["parameters"][name]
            assert got["mean"] == row["mean"] and got["sd"] == row["sd"], (
                f"{name} {label}: mean {got['mean']} sd {got['sd']} against "
                f"{row['mean']} {row['sd']} without the cache")


def test_old_environments_are_removed_and_the_one_in_use_kept(tmp_path):
    base = tmp_path / "janssen"
    for k in range(compile_cache.KEEP_ENVIRONMENTS + 2):
        folder = base / f"graphs-old{k}"
        folder.mkdir(parents=True)
        (folder / "entry.pkl").write_bytes(b"x")
        os.utime(folder, (1000 + k, 1000 + k))
    with compile_cache.enabled(base / "graphs-now"):
        pass
    kept = sorted(p.name for p in base.iterdir())
    newest = [f"graphs-old{k}" for k in range(compile_cache.KEEP_ENVIRONMENTS + 2)]
    want = sorted(["graphs-now", *newest[-(compile_cache.KEEP_ENVIRONMENTS - 1):]])
    assert kept == want, f"kept {kept}, want {want}"


class _ScaleBy(pytensor.graph.op.Op):
    """An Op whose behaviour is a function property (a closure of a factory, here)."""

    __props__ = ("fn",)

    def __init__(self, fn):
        self.fn = fn

    def make_node(self, x):
        x = pt.as_tensor_variable(x)
        return pytensor.graph.basic.Apply(self, [x], [x.type()])

    def perform(self, node, inputs, outputs):
        outputs[0][0] = np.asarray(self.fn(inputs[0]))


def _scaler(k):
    return lambda x: k * x


@pytest.mark.filterwarnings("ignore:Numba will use object mode")
def test_an_op_holding_a_closure_is_never_served_from_the_cache(cache):
    """Two closures of one factory share a name: keyed by it, the second graph would
    compute with the first's closure. Such graphs get no key (compiled as usual)."""
    x = pt.dvector("x")
    before = _counts()
    f2 = _compile([x], pt.sum(pt.exp(_ScaleBy(_scaler(2.0))(x))))
    f3 = _compile([x], pt.sum(pt.exp(_ScaleBy(_scaler(3.0))(x))))
    assert _delta(before, "hits") == 0 and _delta(before, "unkeyed") == 2, \
        compile_cache.statistics()
    point = np.array([0.1, 0.2])
    assert f2(point) == pytest.approx(np.sum(np.exp(2 * point)), rel=1e-14)
    assert f3(point) == pytest.approx(np.sum(np.exp(3 * point)), rel=1e-14)
