"""Scenes from any supported input: WOMD TFRecords and ScenarioNet pickles.

Every command that takes scenes reads them through this module. The format is
chosen by *content*: a file whose first 12 bytes are a TFRecord length and its
valid masked CRC is WOMD; a file starting with a pickle protocol marker is
ScenarioNet; otherwise the extension decides (``.pkl`` / ``.tfrecord``), so a
damaged file still gets the error of the format it claims to be.

A :class:`Source` is one input unit with numbered *records*: the framed
records of one TFRecord file, or the pickle files of one ScenarioNet folder
(or the single file given). A ScenarioNet record may yield several scenes
(windows of a long log, :class:`~flowplan.data.scenarionet.WindowConfig`).
Errors are :class:`~flowplan.core.errors.RecordError` naming the file (and
the record for TFRecords); with ``skip_bad`` they are counted in a
:class:`ReadSummary` instead.
"""

from __future__ import annotations

import glob
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from flowplan.core.errors import InputPathError, RecordError
from flowplan.data.scenarionet.decode import DecodeCounts, WindowConfig
from flowplan.data.scenarionet.reader import MAPPING, SUMMARY, pickle_files, read_pickle
from flowplan.data.types import Scenario
from flowplan.data.womd.reader import ReadSummary, ScenarioRecord, iter_file_records
from flowplan.data.womd.tfrecord import count_records, masked_crc32c

WOMD, SCENARIONET, UNKNOWN = "womd", "scenarionet", "unknown"
__all__ = ["ReadSummary", "ScenarioRecord", "Source", "detect_format", "expand_sources",
           "iter_scenario_records", "iter_source", "read_scenarios"]


def detect_format(path: str | os.PathLike) -> str:
    """``"womd"``, ``"scenarionet"`` or ``"unknown"`` from the first bytes (then the
    extension); reading an unknown file raises the one ``unknown_format`` error."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError as e:
        raise InputPathError(f"{path}: cannot read ({e.strerror})") from None
    if len(head) == 12:
        length_crc = struct.unpack("<I", head[8:12])[0]
        if masked_crc32c(head[:8]) == length_crc:
            return WOMD
    if head[:1] == b"\x80" and len(head) > 1 and 2 <= head[1] <= 5:
        return SCENARIONET
    if path.suffix == ".pkl":
        return SCENARIONET
    if ".tfrecord" in path.name or not head:
        return WOMD
    return UNKNOWN


@dataclass(frozen=True)
class Source:
    """One input with numbered records (see the module doc).

    path: the TFRecord file, or the ScenarioNet folder / file named by the user.
    files: for ScenarioNet, the pickle of each record, in order.
    """

    path: Path
    format: str
    files: tuple[Path, ...] = ()

    def count(self) -> int:
        return count_records(self.path) if self.format == WOMD else len(self.files)


def _is_dataset_dir(p: Path) -> bool:
    return (p / MAPPING).is_file() or (p / SUMMARY).is_file()


def expand_sources(paths: Iterable[str | os.PathLike] | str | os.PathLike) -> list[Source]:
    """Files, globs and directories -> sources, de-duplicated, in a stable order.

    A directory that is a ScenarioNet dataset (or holds ``*.pkl`` files) is one
    ScenarioNet source; otherwise its ``*.tfrecord*`` files are WOMD sources.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Source] = []
    for p in paths:
        p = str(p)
        if os.path.isdir(p):
            d = Path(p)
            shards = sorted(q for q in d.rglob("*") if q.is_file() and ".tfrecord" in q.name)
            pickles = pickle_files(d) if _is_dataset_dir(d) or not shards else []
            if not shards and not pickles:
                raise InputPathError(f"{p}: directory holds no *.tfrecord* or ScenarioNet *.pkl files")
            out += [Source(q, WOMD) for q in shards]
            if pickles:
                out.append(Source(d, SCENARIONET, tuple(pickles)))
        elif os.path.isfile(p):
            out.append(_file_source(Path(p)))
        elif glob.has_magic(p):
            found = sorted(Path(q) for q in glob.glob(p, recursive=True) if os.path.isfile(q))
            if not found:
                raise InputPathError(f"{p}: pattern matches no file")
            out += [_file_source(q) for q in found if q.name not in (SUMMARY, MAPPING)]
        else:
            raise InputPathError(f"{p}: no such file or directory")
    seen: set = set()
    unique = []
    for s in out:
        key = (s.path.resolve(), s.files)
        if key not in seen:
            seen.add(key)
            unique.append(s)
    return unique


def _file_source(p: Path) -> Source:
    fmt = detect_format(p)
    return Source(p, fmt, (p,) if fmt != WOMD else ())


def iter_source(source: Source, start: int = 0, stop: int | None = None, *, skip_bad: bool = False,
                summary: ReadSummary | None = None, validate: bool = True,
                window: WindowConfig = WindowConfig()) -> Iterator[ScenarioRecord]:
    """The scenes of records ``[start, stop)`` of one source."""
    summary = summary if summary is not None else ReadSummary()
    if source.format == SCENARIONET:
        for f in source.files[start:stop]:
            summary.files += 1
            summary.records += 1
            counts = DecodeCounts()
            try:
                scenes = read_pickle(f, window, validate=validate, counts=counts)
            except RecordError as e:
                if not skip_bad:
                    raise
                summary.bad(e)
                continue
            summary.dropped.update(counts.skipped)
            summary.repaired.update(counts.repaired)
            for i, s in enumerate(scenes):
                summary.scenarios += 1
                yield ScenarioRecord(f, i, s)
        return
    if source.format != WOMD:
        e = RecordError(source.path, None, "unknown_format",
                        "neither a WOMD TFRecord nor a ScenarioNet pickle (checked the first bytes)")
        if not skip_bad:
            raise e
        summary.files += 1
        summary.bad(e)
        return
    yield from iter_file_records(source.path, start, stop, skip_bad=skip_bad, summary=summary, validate=validate)


def iter_scenario_records(paths, *, skip_bad: bool = False, summary: ReadSummary | None = None,
                          validate: bool = True, window: WindowConfig = WindowConfig()) -> Iterator[ScenarioRecord]:
    """Every scene of every input (files, globs, directories; any format)."""
    summary = summary if summary is not None else ReadSummary()
    for source in expand_sources(paths):
        yield from iter_source(source, skip_bad=skip_bad, summary=summary, validate=validate, window=window)


def read_scenarios(paths, *, skip_bad: bool = False, summary: ReadSummary | None = None, validate: bool = True,
                   window: WindowConfig = WindowConfig()) -> Iterator[Scenario]:
    """Yield the validated scenarios of ``paths`` (any format)."""
    for rec in iter_scenario_records(paths, skip_bad=skip_bad, summary=summary, validate=validate, window=window):
        yield rec.scenario
