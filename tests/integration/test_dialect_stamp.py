"""The cache stamp with real generation: an XML edit that keeps the file's size and mtime
(as ``rsync -t`` or a restored backup leaves it) still regenerates the bindings, and the new
entry is stamped in its turn (tests/unit/test_codegen_stamp.py has the lookup itself)."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest

import mavlink_dialect
from mavlink_dialect import _codegen, _codegen_cache


def _stamp_of(module: Path) -> Path:
    """The stamp of *module* for this process's context (XML directories, pymavlink)."""
    context = _codegen._stamp_context(_codegen.definitions_dir())
    return _codegen_cache.stamp_path(module, context)

def test_edit_keeping_size_and_mtime_regenerates(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    xml = tmp_path / "xml"
    shutil.copytree(mavlink_dialect.xml_dir(), xml)
    past = time.time_ns() - 3600 * 10**9
    for path in [*xml.iterdir(), xml]:
        os.utime(path, ns=(past, past))
    monkeypatch.setattr(_codegen, "_XML_DIR", xml)
    cache = tmp_path / "cache"
    first = mavlink_dialect.generate(cache)
    assert json.loads(_stamp_of(first).read_text())["key"] == first.parent.name

    main = xml / mavlink_dialect.xml_path().name
    before = main.stat()
    main.write_text(main.read_text().replace("Mean control loop period.",
                                             "Mean control loop perioD."))
    os.utime(main, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert (main.stat().st_size, main.stat().st_mtime_ns) == (before.st_size, before.st_mtime_ns)

    second = mavlink_dialect.generate(cache)
    assert second != first and "Mean control loop perioD." in second.read_text()
    assert "perioD." not in first.read_text()
    assert json.loads(_stamp_of(second).read_text())["key"] == second.parent.name
    assert mavlink_dialect.generate(cache) == second
