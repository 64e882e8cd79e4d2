"""Writing results: strict JSON, and files that a kill at any moment leaves whole or untouched.

JSON is strict (no NaN, no Infinity: `json.dumps(..., allow_nan=False)`). A value that is not a finite number
is written as `null`, and the dict that holds it gets a sibling key `<key>_note` saying what it was:
`{"fall_time_s": null, "fall_time_s_note": "not a number: nan"}`; inside a list the note gives the place,
`"start_position_m_note": "not a number at [1]: inf"`. numpy scalars and arrays become Python numbers and lists.

`atomic_write_bytes` / `atomic_write_text` write a file as a temporary file in the same folder, flushed to
disk, then moved over the target with `os.replace`: a reader sees the old file or the new one, never part.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

NOTE_SUFFIX = "_note"


def _clean(value: Any) -> tuple[Any, list[tuple[str, str]]]:
    """`value` made JSON-ready, and the (place, repr) of every non-number replaced in it that no dict inside
    it has noted already."""
    if isinstance(value, dict):
        return strict_json(value), []
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        out, notes = [], []
        for i, item in enumerate(value):
            clean, inner = _clean(item)
            out.append(clean)
            notes += [(f"[{i}]{place}", text) for place, text in inner]
        return out, notes
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None, [("", repr(value))]
    return value, []


def strict_json(payload: dict) -> dict:
    """A copy of `payload` that strict JSON can hold: non-finite floats as None with a `<key>_note` beside
    them (see the module docstring), numpy values as Python ones."""
    out: dict = {}
    for key, value in payload.items():
        clean, notes = _clean(value)
        out[key] = clean
        if notes:
            places = ", ".join(f"at {place}: {text}" if place else text for place, text in notes)
            out.setdefault(f"{key}{NOTE_SUFFIX}", f"not a number {places}" if notes[0][0] else
                           f"not a number: {places}")
    return out


def json_text(payload: dict, **kwargs: Any) -> str:
    """`payload` as strict JSON text (`strict_json`, then `json.dumps(..., allow_nan=False)`)."""
    return json.dumps(strict_json(payload), allow_nan=False, **kwargs)


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w", **open_kwargs: Any) -> Iterator[IO]:
    """Open a temporary file beside `path` for writing; when the block ends without an exception it is flushed
    to disk and moved over `path` (`os.replace`), otherwise it is removed and `path` is left as it was."""
    path = Path(path)
    # (a name of its own, opened exclusively: unlike mkstemp's, the file gets the umask's permissions)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, mode.replace("w", "x"), **open_kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically (see `atomic_file`)."""
    with atomic_file(path, "wb") as f:
        f.write(data)


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> None:
    """Write `text` to `path` atomically (see `atomic_file`)."""
    with atomic_file(path, "w", encoding=encoding) as f:
        f.write(text)
