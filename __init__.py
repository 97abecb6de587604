"""janssen: Bayesian inference of the friction parameters of confined granular columns.

The repository root is the package ``janssen``; its folders ``models/``,
``inference/`` and ``data/`` are the subpackages ``janssen.models``,
``janssen.inference`` and ``janssen.data`` (``pyproject.toml`` maps them), so
the layout shows the architecture while imports stay namespaced. This file
only gives ``janssen.__version__``.
"""


def __getattr__(name):
    if name == "__version__":
        # local: importlib.metadata costs ~0.1 s (`python -X importtime`), which every
        # `import janssen.x` (so `janssen --help` and every command) would pay up front
        from importlib.metadata import version

        return version("janssen")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
