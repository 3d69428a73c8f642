"""The params file: the values that differ from the defaults, as a JSON object.

``{"ATT_KAPPA": 0.05, "SIM_TWIST_TIME": 250}``.  :func:`write` replaces the file
atomically (a temporary file beside it, flushed to disk, then ``os.replace``), so a crash
leaves the old file or the new one, never half of one.  :func:`read` never raises for the
file's content: a missing file is empty, anything else that is not a JSON object is empty
with one warning.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from mavlink_dialect.params_wire import Number


def write(path: str | os.PathLike[str], values: dict[str, Number]) -> None:
    """Write ``values`` to ``path`` as JSON, atomically."""
    target = Path(path)
    text = json.dumps(values, indent=2) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def read(path: str | os.PathLike[str]) -> tuple[dict[str, object], list[str]]:
    """The ``{name: value}`` object of ``path`` and warnings (empty when all went well)."""
    target = Path(path)
    try:
        text = target.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}, []
    except (OSError, UnicodeDecodeError) as exc:
        return {}, [f"{target}: cannot read parameters ({exc}); defaults kept"]
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        return {}, [f"{target}: invalid JSON ({exc}); defaults kept"]
    if not isinstance(data, dict):
        return {}, [f"{target}: expected a JSON object of name: value; defaults kept"]
    return data, []
