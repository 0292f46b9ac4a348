"""Reading the project's text inputs (configs, annotations, instance maps, results, meta.json files)."""

from __future__ import annotations

import os
from pathlib import Path


class NotText(ValueError):
    """A file that should be UTF-8 text and is not (a binary file under a text file's name)."""


def read_text(path: str | os.PathLike) -> str:
    """The UTF-8 text of `path`; NotText naming the file and the first bad byte where it is not text."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise NotText(f"{path}: not UTF-8 text (byte {e.object[e.start]:#04x} at offset {e.start})") from None
