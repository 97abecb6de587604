"""Fixtures and hooks of the test session (shared helpers live in ``tests/helpers/``).

Every in-process fit of the session reuses the compiled model of its design
(:func:`_compile_once_per_design`); tests of forward functions take the
``input_kind`` fixture to run on each input type of :data:`helpers.checks.INPUT_KINDS`.
"""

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
