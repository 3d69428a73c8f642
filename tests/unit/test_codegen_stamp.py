"""The cache stamp of the dialect bindings: an unchanged tree is found without reading its
XML; any edit (even one that keeps the size and the mtime) falls back to the content hash.

mavgen is not run: the cache entry is planted at the key the content hash gives, which is
all :func:`mavlink_dialect._codegen.generate` looks for (the real regeneration after an
edit is tests/integration/test_mavlink_dialect.py and test_dialect_stamp.py).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest

from mavlink_dialect import _codegen, _codegen_cache

HOUR_NS = 3600 * 10**9


def _age(*paths: Path, ns: int = HOUR_NS) -> None:
    """Set the mtime of *paths* one hour back (older than the racy window)."""
    past = time.time_ns() - ns
    for path in paths:
        os.utime(path, ns=(past, past))



def _stamp_of(module: Path) -> Path:
    """The stamp of *module* for this process's context (XML directories, pymavlink)."""
    context = _codegen._stamp_context(_codegen.definitions_dir())
    return _codegen_cache.stamp_path(module, context)

@pytest.fixture
def tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of our XML directory, an hour old, used as the dialect's XML."""
    xml = tmp_path / "xml"
    shutil.copytree(_codegen.xml_dir(), xml)
    _age(*xml.iterdir(), xml)
    monkeypatch.setattr(_codegen, "_XML_DIR", xml)
    return xml


def _plant(cache: Path) -> Path:
    """A cache entry at the key of the current inputs (content hash); its path."""
    path = _codegen.module_path(cache, _codegen.collect_inputs())
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# planted for {path.parent.name}\n")
    return path


def _no_xml_read(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise AssertionError("the XML was read although the stamp matches")

    monkeypatch.setattr(_codegen, "collect_inputs", refuse)


def test_stamped_entry_is_found_without_reading_xml(
    tree: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    planted = _plant(cache)
    assert not _stamp_of(planted).exists()
    assert _codegen.generate(cache) == planted  # content hash, then the stamp is written
    stamp = json.loads(_stamp_of(planted).read_text())
    assert stamp["key"] == planted.parent.name
    recorded = {row[0] for row in stamp["files"]}
    assert str(tree / _codegen.xml_path().name) in recorded and str(tree) in recorded
    assert str(_codegen.definitions_dir() / "common.xml") in recorded
    _no_xml_read(monkeypatch)
    assert _codegen.generate(cache) == planted


@pytest.mark.parametrize("keep_mtime", [False, True])
def test_same_size_edit_falls_back_to_the_hash(
    tree: Path, tmp_path: Path, keep_mtime: bool
) -> None:
    cache = tmp_path / "cache"
    old = _plant(cache)
    assert _codegen.generate(cache) == old and _stamp_of(old).exists()
    main = tree / _codegen.xml_path().name
    before = main.stat()
    text = main.read_text()
    assert "Mean control loop period." in text
    main.write_text(text.replace("Mean control loop period.", "Mean control loop perioD."))
    if keep_mtime:  # as rsync -t or a restored backup would leave it: only ctime tells
        os.utime(main, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert main.stat().st_size == before.st_size
    new = _plant(cache)
    assert new != old
    assert _codegen.generate(cache) == new


def test_added_include_candidate_invalidates_the_stamp(tree: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    old = _plant(cache)
    assert _codegen.generate(cache) == old
    name, context = old.name, _codegen._stamp_context(_codegen.definitions_dir())
    assert _codegen_cache.find_stamped([cache], name, context) == old
    # A file appearing in our XML directory can change how includes resolve: the
    # directory's own stat is stamped, so the key is computed again.
    (tree / "unrelated.xml").write_text("<mavlink/>")
    assert _codegen_cache.find_stamped([cache], name, context) is None
    assert _codegen.generate(cache) == old  # same key: the inputs did not change


def test_young_inputs_are_not_stamped(tree: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    main = tree / _codegen.xml_path().name
    _age(main, ns=int(_codegen_cache.RACY_S * 1e9 / 4))
    planted = _plant(cache)
    assert _codegen.generate(cache) == planted
    assert not _stamp_of(planted).exists()


def test_stamp_of_another_pymavlink_is_not_used(
    tree: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    old = _plant(cache)
    assert _codegen.generate(cache) == old and _stamp_of(old).exists()
    monkeypatch.setattr(_codegen, "pymavlink_version", lambda: "0.0.0-test")
    new = _plant(cache)
    assert new != old and _codegen.generate(cache) == new


def test_damaged_stamp_is_ignored(tree: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    planted = _plant(cache)
    assert _codegen.generate(cache) == planted
    stamp = _stamp_of(planted)
    for text in ("", "{not json", "[]", json.dumps({"stamp": 1, "key": "x", "files": []})):
        stamp.write_text(text)
        assert _codegen.generate(cache) == planted
    assert json.loads(stamp.read_text())["key"] == planted.parent.name  # written again


def test_two_trees_sharing_a_cache_keep_their_own_stamps(
    tree: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    planted = _plant(cache)
    assert _codegen.generate(cache) == planted
    first = _stamp_of(planted)
    other = tmp_path / "other-checkout" / "xml"
    shutil.copytree(tree, other)
    _age(*other.iterdir(), other)
    monkeypatch.setattr(_codegen, "_XML_DIR", other)
    assert _codegen.generate(cache) == planted  # same content, same key
    second = _stamp_of(planted)
    assert second != first and first.exists() and second.exists()
    monkeypatch.setattr(_codegen, "_XML_DIR", tree)
    _no_xml_read(monkeypatch)
    assert _codegen.generate(cache) == planted


def test_an_input_edited_while_generating_is_not_stamped(tmp_path: Path) -> None:
    # The stamp records the stat as each input was read: an edit after the read (during a
    # slow generation) must not be stamped onto the entry built from the old content.
    xml = tmp_path / "in.xml"
    xml.write_text("<mavlink/>")
    _age(xml)
    read = [_codegen_cache.stat_row(xml)]
    module = tmp_path / "entry" / "bounded_attitude.py"
    module.parent.mkdir()
    module.write_text("x = 1\n")
    assert _codegen_cache.write_stamp(module, "k", ["c"], [xml], expected=read)
    xml.write_text("<mavlink><messages/></mavlink>")  # edited, then aged past the racy window
    _age(xml)
    assert not _codegen_cache.write_stamp(module, "k", ["c2"], [xml], expected=read)
