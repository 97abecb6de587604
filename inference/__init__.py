"""Fitting engines, diagnostics, comparison, reports and the janssen command line."""


def __getattr__(name):
    if name == "__version__":
        # janssen.__version__ (the installed distribution's), read on access
        import janssen

        return janssen.__version__
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
