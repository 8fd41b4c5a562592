"""docs/extending.md's marked blocks, and a directory holding its files as a reader would make it."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "extending.md"


def blocks():
    """``(marker, body)`` of every fenced block the page marks with ``<!-- file: NAME -->``,
    ``<!-- run -->`` (offline commands) or ``<!-- pair -->`` (the pair's command)."""
    text = PAGE.read_text()
    return re.findall(r"<!-- (file: \S+|run|pair) -->\n```\w*\n(.*?)```", text, flags=re.DOTALL)


def write_lab(directory: Path) -> Path:
    """The page's files, written as they stand under ``directory``."""
    for marker, body in blocks():
        if marker.startswith("file: "):
            path = directory / marker[len("file: ") :]
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(body)
    return directory
