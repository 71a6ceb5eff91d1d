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


class UnknownScenes(ConfigError):
    """Scene names a dataset does not hold: `unknown` of the ones asked for, `where` the dataset's own names in
    words; `key` the setting that named them (data.scenes unless a task passed its own)."""

    def __init__(self, unknown: list[str], where: str, key: str = "data.scenes"):
        self.unknown, self.where, self.key = list(unknown), where, key
        verb = "is" if len(self.unknown) == 1 else "are"
        super().__init__(f"{key}: {', '.join(self.unknown)} {verb} not among {where}")


def error_chain(error: BaseException | None):
    """The error, then what caused it (__cause__, else __context__), once each: Hydra wraps a target's own error."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield error
        error = error.__cause__ or error.__context__
