"""One implementation, two array libraries: NumPy or PyTensor by input type.

The forward physics is written once against the small namespace returned by
:func:`namespace`. When every argument is a NumPy array or Python number the
functions evaluate eagerly with NumPy; when any argument is a PyTensor
variable they build a PyTensor graph (which PyMC then differentiates). PyTensor
is imported only in the second case, so NumPy-only use stays fast to import.
"""

from types import SimpleNamespace

import numpy as np

__all__ = ["namespace", "is_tensor"]


def is_tensor(value) -> bool:
    """True when ``value`` is a PyTensor variable (checked without importing it)."""
    return type(value).__module__.startswith("pytensor")


_NUMPY = SimpleNamespace(
    name="numpy",
    exp=np.exp,
    log=np.log,
    log1p=np.log1p,
    expm1=np.expm1,
    log10=np.log10,
    abs=np.abs,
    sqrt=np.sqrt,
    tan=np.tan,
    where=np.where,
    eq=np.equal,
    maximum=np.maximum,
    minimum=np.minimum,
    asarray=lambda x: np.asarray(x, dtype=float),
)

_PYTENSOR = None


def _pytensor_namespace() -> SimpleNamespace:
    global _PYTENSOR
    if _PYTENSOR is None:
        # pytensor: +0.2–0.6 s over NumPy, paid only when a tensor reaches the physics
        # (the NumPy namespace above serves simulate, events and the figures).
        import pytensor.tensor as pt

        _PYTENSOR = SimpleNamespace(
            name="pytensor",
            exp=pt.exp,
            log=pt.log,
            log1p=pt.log1p,
            expm1=pt.expm1,
            log10=pt.log10,
            abs=pt.abs,
            sqrt=pt.sqrt,
            tan=pt.tan,
            where=pt.switch,
            eq=pt.eq,
            maximum=pt.maximum,
            minimum=pt.minimum,
            asarray=pt.as_tensor_variable,
        )
    return _PYTENSOR


def namespace(*values) -> SimpleNamespace:
    """Return the math namespace (NumPy or PyTensor) that suits ``values``.

    Parameters
    ----------
    *values
        Arguments of a forward function: numbers, NumPy arrays or PyTensor
        variables, in any mix.

    Returns
    -------
    SimpleNamespace
        ``exp, log, log1p, expm1, log10, abs, sqrt, tan, where, eq, maximum, minimum,
        asarray`` from NumPy, or their PyTensor equivalents (``where`` is
        ``pt.switch``) if any value is a PyTensor variable.
    """
    if any(is_tensor(v) for v in values):
        return _pytensor_namespace()
    return _NUMPY
