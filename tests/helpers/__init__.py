"""Helpers shared by the tests (``pyproject.toml`` puts ``tests/`` on ``sys.path``).

- :mod:`helpers.references`: mpmath references written from DESIGN.md §2;
- :mod:`helpers.checks`: assertions with their miss, input-type runners, ``check_grad``;
- :mod:`helpers.datasets`: simulated datasets with known truth;
- :mod:`helpers.paths`: the repository's root.

``tests/conftest.py`` holds fixtures and hooks only.
"""
