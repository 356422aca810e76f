"""What C libraries print: libpng, libjpeg and FFmpeg write their complaints about a damaged file
straight to file descriptor 2, beside the one ``error: ...`` line our commands promise.

:func:`quiet_call` runs one decoding call with descriptor 2 pointed at a scratch file and hands
back what was written there, so a caller can fold the library's reason into its own error; when
the call succeeds, the text is passed on to stderr unchanged.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from typing import Any, Callable

_lock = threading.Lock()
_scratch = None


def quiet_call(fn: Callable[..., Any], *args, **kwargs) -> tuple[Any, str]:
    """``(fn(*args, **kwargs), text the call wrote to descriptor 2)``.

    A result of None, or an exception, keeps the text for the caller (the exception is re-raised
    after descriptor 2 is restored); any other result writes it back to descriptor 2.
    """
    global _scratch
    with _lock:
        if _scratch is None:
            _scratch = tempfile.TemporaryFile()
        _scratch.seek(0)
        _scratch.truncate()
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError):
            pass
        saved = os.dup(2)
        os.dup2(_scratch.fileno(), 2)
        failed = True
        try:
            result = fn(*args, **kwargs)
            failed = result is None
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            _scratch.seek(0)
            raw = _scratch.read()
            if raw and not failed:
                os.write(2, raw)
    return result, raw.decode("utf-8", "replace").strip()


def reason(text: str) -> str:
    """The library's last complaint as `` (libpng error: ...)``, or "" when it said nothing."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return f" ({lines[-1][:160]})" if lines else ""


__all__ = ["quiet_call", "reason"]
