"""Fixtures and hooks of the test session (shared helpers live in ``tests/helpers/``).

Every in-process fit of the session reuses the compiled model of its design
(:func:`_compile_once_per_design`); tests of forward functions take the
``input_kind`` fixture to run on each input type of :data:`helpers.checks.INPUT_KINDS`.
"""

import os

import pytest
from helpers.checks import INPUT_KINDS
from janssen.inference import compile_cache, reuse


@pytest.fixture(autouse=True, scope="session")
def _compile_once_per_design():
    """Fits of one design share a compiled model (:func:`janssen.inference.reuse.across_fits`):
    the many in-process fits of the test suite (``test_columns`` alone fits 50 files of
    20 model structures) compile each structure once; the draws are bit-identical to
    fresh builds (``tests/inference/test_reuse.py``)."""
    with reuse.across_fits():
        yield


@pytest.fixture(params=INPUT_KINDS)
def input_kind(request):
    """Input type of the array arguments: ndarray, TensorConstant or TensorVariable."""
    return request.param


@pytest.fixture(autouse=True, scope="session")
def _rewritten_graphs_from_the_cache():
    """The session compiles through the on-disk graph cache, as the command line does
    (:mod:`janssen.inference.compile_cache`; a cached graph computes what a fresh one
    does, bit for bit: ``tests/inference/test_compile_cache.py``)."""
    with compile_cache.enabled():
        yield


#: Test processes pytest-xdist starts for ``-n auto`` at most: each holds PyMC, PyTensor
#: and its compiled models (~0.5–1 GB), and the suite's fits are single-core.
MAX_TEST_WORKERS = 8


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (``pyproject.toml``'s addopts): one worker per CPU, at most
    :data:`MAX_TEST_WORKERS`."""
    return max(1, min(os.cpu_count() or 1, MAX_TEST_WORKERS))


def pytest_collection_modifyitems(config, items):
    """Tests that share a module-scoped fixture run in one xdist worker.

    Under ``--dist loadgroup`` a module fixture would otherwise be built in every
    worker that draws one of its tests (the notebooks' executions, a 40-simulation
    SBC, a gap study). Each test gets the group of its module and of the module-
    (or class-, package-) scoped fixtures it uses, with their parameters; a test
    that names its own ``xdist_group`` (the gap tests, by scenario) keeps it. Tests
    without such a fixture are spread one by one. Without xdist the marks do nothing.
    """
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        params = getattr(getattr(item, "callspec", None), "params", {})
        shared = sorted(
            f"{name}={params[name]}" if name in params else name
            for name, defs in info.name2fixturedefs.items()
            if defs and defs[-1].scope in ("module", "class", "package"))
        if shared:
            item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}:{'+'.join(shared)}"))
