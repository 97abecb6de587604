"""Fitting engines, diagnostics, comparison, reports and the janssen command line."""


def __getattr__(name):
    if name == "__version__":
        # The installed distribution's (``janssen`` itself is a namespace package, so each
        # subpackage carries it). Read on first access: importing importlib.metadata
        # costs ~0.1 s (`python -X importtime`), which `janssen --help` and every command
        # would otherwise pay.
        from importlib.metadata import version

        return version("janssen")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
