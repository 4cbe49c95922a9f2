"""The user's input files: CSV rows (elevation maps, calibration curves) with one-line errors,
and content hashes (the mesh cache is keyed by a file's content, not its path)."""

from __future__ import annotations

import csv
import functools
import hashlib
import os
from pathlib import Path

from .errors import InputError


def read_rows(path, field: str) -> list[list[str]]:
    """The non-blank rows of a CSV file; unreadable files raise InputError naming `field`."""
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(field, f"cannot read {path} ({err})") from None
    return [r for r in rows if r and any(c.strip() for c in r)]


def file_sha256(path) -> str:
    return file_sha256_of_key(*stat_key(path))


def stat_key(path):
    st = os.stat(path)
    return str(Path(path).absolute()), st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=64)
def file_sha256_of_key(path: str, mtime_ns: int, size: int) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()
