"""Cache entries of the generated bindings: the stat stamp, pruning and bytecode.

Finding the cache entry needs its key, a hash of every staged XML file, so each process
would parse the include tree and hash it (about 30 ms) before importing the bindings.  A
stamp written next to the entry's bytecode records, like a ``.pyc`` header does for its
source, the ``(path, st_mtime_ns, st_ctime_ns, st_size)`` of every XML input and of the
directories they were looked up in, with the context of the key (cache format, pymavlink
version, the two XML directories).  When every recorded stat still matches, the entry is
used without reading any XML; otherwise the caller falls back to the content hash.

A stamp is only written when every recorded file is older than :data:`RACY_S`: a file
rewritten within the file system's timestamp granularity after the stamp would otherwise
keep its recorded mtime and size (git's "racily clean" entries).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import time
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path

STAMP_FORMAT = 1
"""Version of the stamp's JSON layout."""

RACY_S = 2.0
"""Minimum age (s) of every stamped file's mtime when the stamp is written."""


def stamp_path(module: Path, context: Sequence[str]) -> Path:
    """Location of the stamp of the generated *module* for *context* (beside its bytecode).

    One stamp per context, so that two trees sharing a cache directory (the same XML in
    two checkouts) do not overwrite each other's.
    """
    tag = zlib.crc32("\0".join(context).encode())
    return module.parent / "__pycache__" / f"{module.stem}.{tag:08x}.stamp.json"


def _stat_row(path: Path) -> list[object] | None:
    """``[path, st_mtime_ns, st_ctime_ns, st_size]`` of *path* (as in the stamp), or None."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [str(path), st.st_mtime_ns, st.st_ctime_ns, st.st_size]


def find_stamped(cache_dirs: Iterable[Path], module_file: str,
                 context: Sequence[str]) -> Path | None:
    """The cached module whose stamp matches *context* and the inputs' current stat, if any.

    Every entry of each cache directory is looked at (at most the current one and a few
    stale ones are kept); nothing but the stamps is read.
    """
    for directory in cache_dirs:
        try:
            entries = [p for p in directory.iterdir() if p.is_dir()]
        except OSError:
            continue
        for entry in entries:
            module = entry / module_file
            try:
                stamp = json.loads(stamp_path(module, context).read_text())
            except (OSError, ValueError):
                continue
            if (
                not isinstance(stamp, dict)
                or stamp.get("stamp") != STAMP_FORMAT
                or stamp.get("key") != entry.name
                or stamp.get("context") != list(context)
                or not isinstance(stamp.get("files"), list)
                or not stamp["files"]
            ):
                continue
            rows = stamp["files"]
            if all(
                isinstance(row, list) and row and _stat_row(Path(str(row[0]))) == row
                for row in rows
            ) and module.is_file():
                return module
    return None


def stat_row(path: Path) -> tuple[str, int, int, int]:
    """What a stamp records of *path*: its name, mtime, ctime (ns) and size (OSError)."""
    st = path.stat()
    return (str(path), st.st_mtime_ns, st.st_ctime_ns, st.st_size)


def write_stamp(module: Path, key: str, context: Sequence[str], files: Iterable[Path], *,
                expected: Iterable[tuple[str, int, int, int]] = ()) -> bool:
    """Record the stat of *files* for the cached *module*; False when not written.

    Not written (the content hash is used next time) when a file is missing, is younger
    than :data:`RACY_S`, differs from its *expected* row (the stat when it was read: edited
    while the module was generated), or the cache is read-only.  Written to a temporary
    file first and moved into place, so concurrent readers see the old stamp or the new one.
    """
    rows, newest_ns = [], time.time_ns() - int(RACY_S * 1e9)
    read = {row[0]: tuple(row) for row in expected}
    for path in files:
        try:
            row = stat_row(path)
        except OSError:
            return False
        if row[1] > newest_ns or read.get(row[0], row) != row:
            return False
        rows.append(list(row))
    target = stamp_path(module, context)
    text = json.dumps({"stamp": STAMP_FORMAT, "key": key, "context": list(context),
                       "files": rows})
    try:
        target.parent.mkdir(exist_ok=True)
        staged = target.with_name(f"{target.name}.{os.getpid()}.tmp")
        staged.write_text(text)
        os.replace(staged, target)
    except OSError:
        return False
    return True


def prune(cache_dir: Path, keep: str, module_file: str, keep_stale: int) -> None:
    """Remove cache entries other than *keep*, except the *keep_stale* newest.

    Stale entries are kept for other environments (pymavlink versions) that
    share the cache directory, so they do not regenerate on every import.
    """
    try:
        stale = [
            p
            for p in cache_dir.iterdir()
            if p.is_dir() and p.name != keep and (p / module_file).exists()
        ]
        stale.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for entry in stale[keep_stale:]:
        for child in sorted(entry.rglob("*"), reverse=True):
            with contextlib.suppress(OSError):
                child.rmdir() if child.is_dir() else child.unlink()
        with contextlib.suppress(OSError):
            entry.rmdir()


def precompile(path: Path) -> None:
    """Write the generated module's bytecode once.

    Also under PYTHONDONTWRITEBYTECODE, which would otherwise make every process compile
    the 1.8 MB module again (about 0.2 s).
    """
    pyc = Path(importlib.util.cache_from_source(str(path)))
    if pyc.is_file():
        return
    import py_compile

    try:
        staged = pyc.with_name(f"{pyc.name}.{os.getpid()}.tmp")
        py_compile.compile(str(path), cfile=str(staged), doraise=True)
        os.replace(staged, pyc)
    except (OSError, py_compile.PyCompileError):
        return  # read-only cache: compile in memory each time, as before
