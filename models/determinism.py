"""Bit-identical results in every process: PyTensor's Numba kernels without fastmath.

PyTensor compiles graphs with Numba and, by default, with LLVM's fastmath
flags (``reassoc``, ``contract``, ``afn``, ``arcp``, ``nsz``). Under those
flags the same graph compiles to code that rounds differently (by up to
1 ulp in ``logp`` and its gradient, at about 15 % of points of the tripod
model) depending on whether its sub-kernels were compiled in this process or
loaded from PyTensor's on-disk Numba cache. NUTS amplifies the ulp along
its trajectories, so a fit with a cold cache and the same fit with a warm one
(another process, a pool worker) differed at 1e-11 to 2e-8 relative in their
summaries (issue 15). With fastmath off both paths give the same bits; the
experiments are in docs/validation.md, "Reproducibility".

Fastmath is also unsafe for this code on its own terms: ``reassoc`` and
``afn`` may rewrite the compensated forms of :mod:`.special` (``log_exprel``
near 0) that exist to avoid cancellation.
"""

import os
import sys

__all__ = ["deterministic_pytensor"]

_FLAG = "numba__fastmath"


def deterministic_pytensor() -> None:
    """Turn off ``numba__fastmath`` unless the user chose it in ``PYTENSOR_FLAGS``.

    Runs when :mod:`janssen.models` is imported, so before janssen compiles any
    graph. If PyTensor is not imported yet (``import janssen.models`` stays
    NumPy-only and fast) the flag goes into ``PYTENSOR_FLAGS``, which PyTensor
    reads on import and which spawned worker processes inherit; otherwise it is
    set on ``pytensor.config``, read whenever a graph is compiled (it is part
    of the Numba cache key, so kernels of the two settings never mix).
    """
    flags = os.environ.get("PYTENSOR_FLAGS", "")
    if _FLAG in flags:
        return  # the user's explicit choice
    if "pytensor" in sys.modules:
        sys.modules["pytensor"].config.numba__fastmath = False
    else:
        os.environ["PYTENSOR_FLAGS"] = f"{_FLAG}=False,{flags}" if flags else f"{_FLAG}=False"


deterministic_pytensor()
