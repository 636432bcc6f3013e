"""Errors raised for bad data-set input.

Every error names where the problem is (file, episode, key, frame) and what was found versus
what was expected, so a user converting their own recordings can fix the source instead of
guessing. All derive from `DataError`, itself a `ValueError`, so callers may catch either.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


class DataError(ValueError):
    """Base class: bad or inconsistent data-set content.

    Args:
        problem: what is wrong, one short sentence.
        file: the file involved, if any.
        episode: the episode index involved, if any.
        key: the feature key involved, if any.
        value: the offending value (shape, dtype, number ...), if any.
        expected: what was expected instead, if known.
        frame: the frame index inside the episode, if any.
    """

    def __init__(
        self,
        problem: str,
        *,
        file: str | Path | None = None,
        episode: int | None = None,
        key: str | None = None,
        value: Any = None,
        expected: Any = None,
        frame: int | None = None,
    ) -> None:
        self.problem = problem
        self.file = None if file is None else str(file)
        self.episode = episode
        self.key = key
        self.value = value
        self.expected = expected
        self.frame = frame
        super().__init__(self._format())

    def _format(self) -> str:
        parts = [self.problem]
        for label, item in (
            ("file", self.file),
            ("episode", self.episode),
            ("frame", self.frame),
            ("key", self.key),
            ("value", self.value),
            ("expected", self.expected),
        ):
            if item is not None:
                parts.append(f"{label}={item!r}" if isinstance(item, str) else f"{label}={item}")
        return " | ".join(parts)

    def __reduce__(self):  # picklable across DataLoader workers despite keyword-only fields
        return (_rebuild, (type(self), self.problem, self.__dict__.copy()))


def _rebuild(cls, problem, state):
    fields = {k: state.get(k) for k in ("file", "episode", "key", "value", "expected", "frame")}
    return cls(problem, **fields)


class DatasetNotFoundError(DataError):
    """The root does not exist or is not a complete data set (no meta/info.json)."""


class DatasetExistsError(DataError):
    """The writer would overwrite an existing data set without overwrite=True."""


class SchemaError(DataError):
    """Shape, dtype or feature set differs from the declared features (or between episodes)."""


class MissingStreamError(SchemaError):
    """A declared stream/feature is absent from a frame, a file or the data set."""


class CameraNotFoundError(MissingStreamError):
    """A camera named in the config is not a video/image feature of the data set."""


class TimestampError(DataError):
    """Timestamps are non-monotonic, duplicated, or off the frame grid."""


class NonFiniteError(DataError):
    """NaN or inf in a numeric stream."""


class EmptyEpisodeError(DataError):
    """An episode with no frames."""


class CorruptFileError(DataError):
    """A parquet, json or video file cannot be read."""


class StatsMismatchError(DataError):
    """Statistics missing, or their dimensions do not match the data."""
