"""Errors that are the user's: bad files, bad values. Entry points print them in one line, exit 2."""

from __future__ import annotations

from pathlib import Path


class SemmapError(Exception):
    """Base of every error caused by the user's input rather than by a bug."""


class DataError(SemmapError):
    """A file (or folder) is missing, unreadable or holds wrong content."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


class ConfigError(SemmapError):
    """A configuration value is out of range or inconsistent."""
