"""The params file: the values that differ from the defaults, as a JSON object.

``{"ATT_KAPPA": 0.05, "SIM_TWIST_TIME": 250}``.  :func:`write` replaces the file
atomically (a temporary file beside it, flushed to disk, then ``os.replace``), so a crash
leaves the old file or the new one, never half of one.  :func:`read` never raises for the
file's content, its type or its size: a missing file is empty, anything else that is not a
small regular file holding a JSON object is empty with one warning.  :class:`Saver`
reports a failed save once and retries it.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from airframe.files import MAX_CONFIG_BYTES, FileRefused, read_small_file
from mavlink_dialect import mavlink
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


MAX_FILE_BYTES = MAX_CONFIG_BYTES
"""Largest params file read (1 MiB): the whole table as JSON is about 400 bytes."""


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number")


def read(path: str | os.PathLike[str]) -> tuple[dict[str, object], list[str]]:
    """The ``{name: value}`` object of ``path`` and warnings (empty when all went well).

    Never raises and never blocks: a missing file is empty with no warning; a path that is
    not a regular file (a FIFO, a device, a directory: refused before it is opened; opened
    non-blocking besides), a file over :data:`MAX_FILE_BYTES`, bytes that are not UTF-8, and
    text that is not a JSON object (bad syntax, nesting too deep, an integer over Python's
    digit limit, the ``NaN``/``Infinity`` literals) are empty with one warning.
    """
    target = Path(path)

    def refused(why: object) -> tuple[dict[str, object], list[str]]:
        return {}, [f"{target}: cannot read parameters ({why}); defaults kept"]

    try:
        raw = read_small_file(target, MAX_FILE_BYTES)
    except FileNotFoundError:
        return {}, []
    except FileRefused as exc:
        return refused(exc)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return refused(f"not UTF-8: {exc.reason} at byte {exc.start}")
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except RecursionError:
        return {}, [f"{target}: invalid JSON (nested too deeply); defaults kept"]
    except (ValueError, OverflowError) as exc:  # JSONDecodeError is a ValueError
        return {}, [f"{target}: invalid JSON ({str(exc)[:120]}); defaults kept"]
    if not isinstance(data, dict):
        return {}, [f"{target}: expected a JSON object of name: value; defaults kept"]
    return data, []


class Saver:
    """Saves the params file, reports a failure once per episode and retries until it works.

    ``save(path)`` writes the file (:meth:`autopilot.params.ParamStore.save`); ``report
    (severity, text)`` sends a STATUSTEXT.  The first failure of an episode is reported as
    ``params: save failed (REASON): will retry`` (MAV_SEVERITY_WARNING), later ones are not;
    a save is then owed: :meth:`retry` (from a timer) and every :meth:`save` (on the next
    change) try again, and the first success ends the episode with ``params: saved``
    (MAV_SEVERITY_INFO).  With ``path`` None (no params file) nothing is done.  Never
    raises for the file system.
    """

    def __init__(self, path: str | os.PathLike[str] | None,
                 save: Callable[[str | os.PathLike[str]], None],
                 report: Callable[[int, str], None]) -> None:
        self.path = path
        self._save = save
        self._report = report
        self.pending = False
        """True while a failed save is owed."""
        self.failures = 0
        """Failed attempts of the current episode."""

    def save(self) -> bool:
        """Write the file now; True when it is written (or there is no file)."""
        if self.path is None:
            return True
        try:
            self._save(self.path)
        except (OSError, ValueError) as exc:
            self.failures += 1
            if not self.pending:
                self.pending = True
                reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
                self._report(mavlink.MAV_SEVERITY_WARNING,
                             f"params: save failed ({reason}): will retry")
            return False
        if self.pending:
            self._report(mavlink.MAV_SEVERITY_INFO,
                         f"params: saved after {self.failures} failed attempts")
        self.pending = False
        self.failures = 0
        return True

    def retry(self) -> bool:
        """Try again if a save is owed; True when nothing is owed any more."""
        return self.save() if self.pending else True
