"""The repository's folders, found from this file's place (``tests/helpers/paths.py``).

Tests name repository files through :data:`REPO`, not through
``Path(__file__).parents[n]`` of their own file, so moving a test file to
another folder of ``tests/`` cannot silently point it at the wrong place.
"""

from pathlib import Path

#: The repository's root (the folder holding ``pyproject.toml``).
REPO = Path(__file__).resolve().parents[2]

__all__ = ["REPO"]
