"""Bundled datasets (see README.md in this folder for what each file is)."""

from pathlib import Path

__all__ = ["DATA_DIR", "path"]

DATA_DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Return the path of the bundled dataset ``name`` (a file name in data/)."""
    return DATA_DIR / name
