"""The docs the package cites exist in the repository (issue 33: the design the code cites lives in docs/)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_doc_the_package_cites_is_in_docs():
    cited = {(p.relative_to(ROOT).as_posix(), m)
             for p in (ROOT / "flowplan").rglob("*.py")
             for m in re.findall(r"docs/([A-Za-z_]+\.md)", p.read_text(encoding="utf-8"))}
    assert cited, "the package cites no docs/*.md at all: the pattern is wrong"
    missing = sorted((f, m) for f, m in cited if not (ROOT / "docs" / m).is_file())
    assert not missing, f"cited but not in docs/: {missing}"
