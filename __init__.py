"""janssen: Bayesian inference of the friction parameters of confined granular columns.

The public Python API (:mod:`janssen.api`), imported on first use::

    import janssen

    datasets = janssen.load("data/column_velocity_rh.csv")   # read and check files
    janssen.check(datasets)                                   # scenes, parameters, priors
    result = janssen.fit(datasets)                            # the posterior and its summary
    janssen.gap(["column.csv", "slider.csv", "tripod.csv"])   # K or µ?
    janssen.design(datasets, target="p")                      # which measurement next?
    janssen.events("record.csv")                              # slip events of a force record
    janssen.simulate("column", "design.csv", params={...})    # data from the forward models

The repository root is the package ``janssen``; its folders ``models/``,
``inference/`` and ``data/`` are the subpackages ``janssen.models``,
``janssen.inference`` and ``janssen.data`` (``pyproject.toml`` maps them), so
the layout shows the architecture while imports stay namespaced.

Every name here is resolved lazily (PEP 562 ``__getattr__``): ``import janssen``
loads no NumPy, pandas or PyMC, so ``janssen --help`` (whose entry point imports
this package first) stays fast; ``janssen.load`` and ``janssen.check`` load no
PyMC either, and the first ``janssen.fit`` does.
"""

#: The public API, each a function of :mod:`janssen.api`.
__all__ = ["load", "fit", "gap", "design", "events", "simulate", "check", "__version__"]

_API = frozenset(__all__) - {"__version__"}


def __getattr__(name):
    if name in _API:
        # local: janssen.api imports NumPy and the models (~0.5 s), which `import
        # janssen` and `janssen --help` should not pay (module docstring)
        from . import api

        return getattr(api, name)
    if name == "__version__":
        # local: importlib.metadata costs ~0.1 s (`python -X importtime`), which every
        # `import janssen.x` (so `janssen --help` and every command) would pay up front
        from importlib.metadata import version

        return version("janssen")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *__all__})
