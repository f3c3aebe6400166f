"""Exceptions users see. Every data error names the file and the 0-based record.

The CLI turns any :class:`FlowplanError` into a one-line message and a non-zero
exit code; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class FlowplanError(Exception):
    """Base class for errors caused by input or configuration, not by a bug."""


class ScenarioValidationError(FlowplanError, ValueError):
    """A decoded scenario breaks the typed model's invariants (shape, NaN, index)."""


class RecordError(FlowplanError):
    """A problem with one record of one file.

    ``kind`` is a short stable tag used to count skipped records by reason
    (``crc``, ``truncated``, ``not_scenario``, ``tf_example``, ``invalid`` ...).
    ``fatal_for_file`` is True when the framing itself is broken so no later
    record of the same file can be trusted (the reader then moves on to the
    next file when skipping). ``index`` is None for one-scenario files
    (ScenarioNet pickles), whose errors name the file alone.
    """

    def __init__(self, path: str, index: int | None, kind: str, reason: str, *, fatal_for_file: bool = False):
        self.path = str(path)
        self.index = index
        self.kind = kind
        self.reason = reason
        self.fatal_for_file = fatal_for_file
        where = f"{self.path}: " if index is None else f"{self.path}: record {index}: "
        super().__init__(where + reason)


class ScenarioFormatError(FlowplanError):
    """A payload that is not a usable scenario of its format; ``kind`` is the tag
    the readers count it by (the caller adds the file and record)."""

    def __init__(self, kind: str, reason: str):
        self.kind = kind
        super().__init__(reason)


class InputPathError(FlowplanError):
    """A path, glob or directory given by the user matched no readable file."""
