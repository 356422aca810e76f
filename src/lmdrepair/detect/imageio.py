"""Image reading with one-line errors naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmdrepair.errors import InputError


def read_image(path: str | Path, color: bool = True) -> np.ndarray:
    """Read an image file → (H, W, 3) uint8 BGR (``color``) or (H, W) uint8 gray.

    16-bit images are scaled to 8 bit. Raises :class:`InputError` naming the file when
    it is missing, unreadable, or has no pixels.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty image file")
    data = np.fromfile(path, np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    if img.size == 0 or img.shape[0] == 0 or img.shape[1] == 0:
        raise InputError(f"{path}: image has no pixels")
    if img.dtype == np.uint16:
        img = (img / 257).astype(np.uint8)
    elif img.dtype != np.uint8:
        f = img.astype(np.float64)
        lo, hi = np.nanmin(f), np.nanmax(f)
        img = np.zeros(f.shape, np.uint8) if hi <= lo else ((f - lo) / (hi - lo) * 255).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if color:
        return img if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
