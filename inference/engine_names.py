"""The names of the inference engines, importable without loading any of them.

``janssen --help`` builds its ``--engine`` choices from :data:`ENGINES`
before anything heavy is imported; :mod:`.engines` runs them.
"""

__all__ = ["ENGINES"]

#: The engines of :func:`janssen.inference.engines.run_engine`, default first.
ENGINES = ("nuts", "nutpie", "laplace", "advi", "grid")
