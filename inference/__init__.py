"""Fitting engines, diagnostics, comparison, reports and the janssen command line."""


def __getattr__(name):
    # ``__version__`` is the installed distribution's (``janssen`` itself is a namespace
    # package, so each subpackage carries it). Read on first access: importing
    # importlib.metadata costs ~0.2 s (`python -X importtime`), which `janssen --help` and
    # every command would otherwise pay.
    if name == "__version__":
        from importlib.metadata import version

        return version("janssen")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
