"""Read ScenarioNet pickles: one file, a folder of them, or a dataset folder.

A ScenarioNet *dataset* is a folder with ``dataset_summary.pkl`` (file name
-> metadata) and ``dataset_mapping.pkl`` (file name -> sub-folder relative
to the dataset, e.g. ``name_3``); the scenario files (``sd_*.pkl``) lie in
those sub-folders, possibly in another database (merged datasets map to
``../other``). Any other folder contributes its ``*.pkl`` files, recursively.
Every pickle is loaded with :mod:`~flowplan.data.scenarionet.safe_pickle`.
"""

from __future__ import annotations

import os
from pathlib import Path

from flowplan.core.errors import InputPathError, RecordError, ScenarioValidationError
from flowplan.data.scenarionet.decode import DecodeCounts, ScenarioNetError, WindowConfig, decode_scenarionet
from flowplan.data.scenarionet.safe_pickle import load
from flowplan.data.types import Scenario

SUMMARY = "dataset_summary.pkl"
MAPPING = "dataset_mapping.pkl"


def pickle_files(folder: str | os.PathLike) -> list[Path]:
    """The scenario pickles of a folder, in a stable order (see the module doc)."""
    folder = Path(folder)
    mapping_file = folder / MAPPING
    if mapping_file.is_file():
        mapping = load(mapping_file)
        if not isinstance(mapping, dict):
            raise RecordError(mapping_file, None, "not_scenario", "dataset_mapping.pkl is not a dict of file -> folder")
        files = [folder / str(sub) / str(name) for name, sub in sorted(mapping.items(), key=lambda kv: str(kv[0]))]
        missing = [f for f in files if not f.is_file()]
        if missing:
            raise InputPathError(f"{mapping_file}: {len(missing)} of {len(files)} listed scenario files are "
                                 f"missing (first: {missing[0]})")
        return files
    return sorted(p for p in folder.rglob("*.pkl") if p.is_file() and p.name not in (SUMMARY, MAPPING))


def read_pickle(path: str | os.PathLike, window: WindowConfig = WindowConfig(), *, validate: bool = True,
                counts: DecodeCounts | None = None) -> list[Scenario]:
    """All windows of one ScenarioNet file; every problem is a :class:`RecordError`
    naming the file (kinds: refused_global, truncated, not_pickle, not_scenario,
    invalid, too_short, sample_rate)."""
    data = load(path)
    try:
        scenes = decode_scenarionet(data, window, counts)
    except ScenarioNetError as e:
        raise RecordError(path, None, e.kind, str(e)) from None
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
        raise RecordError(path, None, "invalid", f"malformed ScenarioNet scenario ({type(e).__name__}: {e})") from None
    if validate:
        for s in scenes:
            try:
                s.validate()
            except ScenarioValidationError as e:
                raise RecordError(path, None, "invalid", f"window {s.scenario_id}: invalid scenario: {e}") from None
    return scenes
