"""Image files named on a command line: files as given, folders expanded to their images."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from lmdrepair.errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def image_files(inputs: Iterable[str | Path]) -> list[Path]:
    """Image files from files and folders (a folder: its image files by suffix, sorted by name, not
    its sub-folders). A path that is neither, or nothing found at all, is an :class:`InputError`."""
    inputs = [Path(x) for x in inputs]
    out: list[Path] = []
    for p in inputs:
        if p.is_dir():
            out.extend(sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES))
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    if not out:
        raise InputError(f"{', '.join(str(x) for x in inputs) or 'IMAGES'}: no image files")
    return out
