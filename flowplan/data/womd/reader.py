"""Read WOMD Scenario records from files, globs or directories, lazily.

``read_scenarios`` streams one scenario at a time. Every problem is a
:class:`~flowplan.core.errors.RecordError` naming the file and the 0-based record
index; with ``skip_bad=True`` the record is skipped and counted by reason in
a :class:`ReadSummary` instead (framing errors skip the rest of that file,
since no later record boundary can be trusted). A record whose CRC fails is
never decoded.
"""

from __future__ import annotations

import glob
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from flowplan.data.types import Scenario
from flowplan.data.womd.decode import NotAScenarioError, decode_scenario
from flowplan.data.womd.tfrecord import iter_records
from flowplan.core.errors import InputPathError, RecordError, ScenarioValidationError

#: Names accepted inside a directory: WOMD shards look like
#: ``training.tfrecord-00000-of-01000``; ours end in ``.tfrecord``.
_SHARD_MARKER = ".tfrecord"


def expand_paths(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Files, shell globs and directories -> a sorted, de-duplicated file list.

    A directory contributes its files whose name contains ``.tfrecord``
    (recursively). Raises :class:`InputPathError` for a path that matches
    nothing.
    """
    out: list[Path] = []
    for p in paths:
        p = str(p)
        if os.path.isdir(p):
            found = sorted(q for q in Path(p).rglob("*") if q.is_file() and _SHARD_MARKER in q.name)
            if not found:
                raise InputPathError(f"{p}: directory holds no *.tfrecord* files")
            out += found
        elif os.path.isfile(p):
            out.append(Path(p))
        elif glob.has_magic(p):
            found = sorted(Path(q) for q in glob.glob(p, recursive=True) if os.path.isfile(q))
            if not found:
                raise InputPathError(f"{p}: pattern matches no file")
            out += found
        else:
            raise InputPathError(f"{p}: no such file or directory")
    seen: set[Path] = set()
    unique = []
    for q in out:
        key = q.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(q)
    return unique


@dataclass
class ReadSummary:
    """Counts of what a read saw. ``skipped`` is keyed by the error kind."""

    files: int = 0
    records: int = 0
    scenarios: int = 0
    skipped: Counter = field(default_factory=Counter)
    errors: list[str] = field(default_factory=list)
    unknown_map_features: int = 0
    dropped: Counter = field(default_factory=Counter)  # ScenarioNet items of unknown kinds, by kind
    repaired: Counter = field(default_factory=Counter)  # ScenarioNet values fixed on reading, by kind

    def as_dict(self) -> dict:
        return {
            "files": self.files,
            "records": self.records,
            "scenarios": self.scenarios,
            "skipped": dict(self.skipped),
            "errors": list(self.errors),
            "unknown_map_features": self.unknown_map_features,
            "dropped": dict(self.dropped),
            "repaired": dict(self.repaired),
        }

    def line(self) -> str:
        skipped = sum(self.skipped.values())
        why = ", ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
        s = f"{self.scenarios} scenarios from {self.records} records in {self.files} files"
        if skipped:
            s += f"; {skipped} skipped ({why})"
        if self.unknown_map_features:
            s += f"; {self.unknown_map_features} map features of unknown kind ignored"
        if self.dropped:
            s += "; dropped " + ", ".join(f"{k}: {v}" for k, v in sorted(self.dropped.items()))
        if self.repaired:
            s += "; repaired " + ", ".join(f"{k}: {v}" for k, v in sorted(self.repaired.items()))
        return s

    def bad(self, e: RecordError) -> None:
        """Count a skipped record."""
        self.skipped[e.kind] += 1
        self.errors.append(str(e))


@dataclass(frozen=True)
class ScenarioRecord:
    """A decoded scenario and where it came from: ``path`` is the file, ``index``
    the record (TFRecord) or the window (ScenarioNet) in that file."""

    path: Path
    index: int
    scenario: Scenario


def decode_record(path: str | os.PathLike, index: int, data: bytes, *, validate: bool = True):
    """Decode one record's bytes; errors become :class:`RecordError`."""
    try:
        scenario, info = decode_scenario(data)
        if validate:
            scenario.validate()
    except NotAScenarioError as e:
        raise RecordError(path, index, e.kind, str(e)) from None
    except ScenarioValidationError as e:
        raise RecordError(path, index, "invalid", f"invalid scenario: {e}") from None
    return scenario, info


def iter_file_records(path: str | os.PathLike, start: int = 0, stop: int | None = None, *,
                      skip_bad: bool = False, summary: ReadSummary | None = None,
                      validate: bool = True) -> Iterator[ScenarioRecord]:
    """The scenarios of records ``[start, stop)`` of one TFRecord file."""
    summary = summary if summary is not None else ReadSummary()
    path = Path(path)
    summary.files += 1
    while True:  # restarted after a skipped data-CRC error
        try:
            for index, data in iter_records(path, start=start):
                if stop is not None and index >= stop:
                    return
                summary.records += 1
                try:
                    scenario, info = decode_record(path, index, data, validate=validate)
                except RecordError as e:
                    if not skip_bad:
                        raise
                    summary.bad(e)
                    continue
                summary.scenarios += 1
                summary.unknown_map_features += info.unknown_map_features
                yield ScenarioRecord(path, index, scenario)
            return
        except RecordError as e:
            if not skip_bad:
                raise
            summary.bad(e)
            if e.fatal_for_file:
                return
            summary.records += 1
            start = e.index + 1


def iter_scenario_records(
    paths: Iterable[str | os.PathLike] | str | os.PathLike,
    *,
    skip_bad: bool = False,
    summary: ReadSummary | None = None,
    validate: bool = True,
) -> Iterator[ScenarioRecord]:
    """Yield every scenario of every TFRecord file with its file and record index."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    summary = summary if summary is not None else ReadSummary()
    for path in expand_paths(paths):
        yield from iter_file_records(path, skip_bad=skip_bad, summary=summary, validate=validate)


def read_scenarios(paths, *, skip_bad: bool = False, summary: ReadSummary | None = None,
                   validate: bool = True) -> Iterator[Scenario]:
    """Yield the validated scenarios of ``paths`` (files, globs, directories)."""
    for rec in iter_scenario_records(paths, skip_bad=skip_bad, summary=summary, validate=validate):
        yield rec.scenario
