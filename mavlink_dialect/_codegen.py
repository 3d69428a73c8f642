"""Generate, cache and load the pymavlink bindings of the dialect.

The dialect XML includes ``common.xml``; the copy shipped with the installed
pymavlink (and the files it includes) is staged next to our XML in a temporary
directory, because mavgen resolves ``<include>`` relative to the including
file. The generated Python module is cached under a key hashing every staged
XML file, the pymavlink version and this module's cache format, so editing
any input regenerates it; a stamp of the inputs' stat gives the key of an
unchanged tree without reading the XML (:mod:`mavlink_dialect._codegen_cache`).
Writes go to a temporary file in the cache directory
followed by :func:`os.replace`, so concurrent importers never see a partial
file.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from . import _codegen_cache

if TYPE_CHECKING:  # the XML, hashing and temporary files only when (re)generating
    import xml.etree.ElementTree as ET

DIALECT_NAME = "bounded_attitude"
"""Dialect name: XML stem, generated module's ``DIALECT`` and pymavlink name."""

MODULE_NAME = "mavlink_dialect.mavlink"
"""Import name of the generated module."""

MSG_ID_RANGE = range(61000, 61100)
"""Message ids reserved for the messages of this dialect (see README.md)."""

COMPAT_XML = f"{DIALECT_NAME}_compat.xml"
"""Our copies of upstream messages missing from pymavlink's bundled XML."""

CACHE_DIR_ENV = "MAVLINK_DIALECT_CACHE_DIR"
"""Environment variable overriding the cache directory."""

# Bump when the staging or generation logic changes the generated output.
_CACHE_FORMAT = "1"
_KEEP_STALE = 2  # stale cache entries kept (other pymavlink versions, ...)
_XML_DIR = Path(__file__).resolve().parent / "xml"
_PACKAGE_CACHE = Path(__file__).resolve().parent / "_generated"


class DialectError(RuntimeError):
    """The dialect could not be staged, validated or generated."""


def xml_dir() -> Path:
    """Directory holding the dialect's own XML files."""
    return _XML_DIR


def xml_path() -> Path:
    """Path of the dialect's main XML file."""
    return _XML_DIR / f"{DIALECT_NAME}.xml"


def pymavlink_version() -> str:
    """Version of the installed pymavlink."""
    import pymavlink

    version = getattr(pymavlink, "__version__", None)
    if version is None:  # pragma: no cover - very old pymavlink
        from importlib.metadata import version as dist_version

        version = dist_version("pymavlink")
    return str(version)


def definitions_dir() -> Path:
    """Directory of the MAVLink XML shipped with pymavlink (has common.xml).

    ``$MDEF/v1.0`` (the variable mavgen also honours) wins if set; then the
    ``message_definitions/v1.0`` of a source install, then ``dialects/v20``
    of a wheel install.
    """
    import pymavlink

    base = Path(pymavlink.__file__).resolve().parent
    candidates = [
        base / "message_definitions" / "v1.0",
        base.parent / "message_definitions" / "v1.0",
        base / "dialects" / "v20",
    ]
    mdef = os.environ.get("MDEF")
    if mdef:
        candidates.insert(0, Path(mdef) / "v1.0")
    for candidate in candidates:
        if (candidate / "common.xml").is_file():
            return candidate
    raise DialectError(
        "common.xml not found in pymavlink; looked in " + ", ".join(str(c) for c in candidates)
    )


def _includes(root: ET.Element, where: Path) -> list[str]:
    names = []
    for element in root.findall("include"):
        name = (element.text or "").strip()
        if not name or Path(name).name != name:
            raise DialectError(f"{where}: unsupported include {name!r} (bare file names only)")
        names.append(name)
    return names


@dataclass(frozen=True)
class Inputs:
    """Staged XML inputs of one generation and their cache key."""

    files: dict[str, bytes]
    """Staged file name -> content; all files live in one directory."""
    key: str
    """Hex digest naming the cache entry."""
    with_compat: bool
    """Whether the compat XML (upstream messages the bundled XML lacks) is used."""
    sources: tuple[Path, ...] = ()
    """Paths the files were read from (what the cache stamp records)."""
    read_stats: tuple[tuple[str, int, int, int], ...] = ()
    """The stat of the two XML directories and of each source as it was read: a stamp is
    written only if they are unchanged (an edit during generation is not stamped)."""


def collect_inputs(definitions: Path | None = None) -> Inputs:
    """Resolve the include tree of the dialect and compute its cache key.

    Includes are looked up in our XML directory first, then in *definitions*
    (default :func:`definitions_dir`). Messages of the compat XML that the
    shipped definitions already define are dropped from it (the include too when
    none is left), so that mavgen does not see a message id twice.
    """
    import hashlib
    import xml.etree.ElementTree as ET

    definitions = definitions if definitions is not None else definitions_dir()
    main = xml_path()
    files: dict[str, bytes] = {}
    sources: list[Path] = []
    shipped_messages: dict[int, str] = {}
    shipped_enums: set[str] = set()
    pending: list[tuple[str, Path]] = [(main.name, main)]
    stats = [_codegen_cache.stat_row(d) for d in (_XML_DIR, definitions)]
    while pending:
        name, path = pending.pop()
        if name in files:
            continue
        try:
            stats.append(_codegen_cache.stat_row(path))
            data = path.read_bytes()
            root = ET.fromstring(data)
        except (OSError, ET.ParseError) as exc:
            raise DialectError(f"cannot read {path}: {exc}") from exc
        files[name] = data
        sources.append(path)
        if path.parent != _XML_DIR:
            for message in root.iter("message"):
                shipped_messages[int(message.get("id", "-1"))] = message.get("name", "")
            shipped_enums.update(enum.get("name", "") for enum in root.iter("enum"))
        for include in _includes(root, path):
            ours = _XML_DIR / include
            if ours.is_file() and path.parent == _XML_DIR:
                pending.append((include, ours))
            elif (definitions / include).is_file():
                pending.append((include, definitions / include))
            else:
                raise DialectError(f"{path}: included file {include} not found")

    with_compat = COMPAT_XML in files
    if with_compat:
        compat = _without_shipped(files[COMPAT_XML], shipped_messages, shipped_enums)
        if compat is None:
            include = f"<include>{COMPAT_XML}</include>".encode()
            if files[main.name].count(include) != 1:
                raise DialectError(f"{main}: expected exactly one {include.decode()}")
            files[main.name] = files[main.name].replace(include, b"")
            del files[COMPAT_XML]
            with_compat = False
        else:
            files[COMPAT_XML] = compat

    digest = hashlib.sha256()
    for part in (_CACHE_FORMAT, pymavlink_version(), "2.0"):
        digest.update(part.encode() + b"\0")
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return Inputs(files=files, key=digest.hexdigest()[:20], with_compat=with_compat,
                  sources=tuple(sources), read_stats=tuple(stats))


def _stamp_context(definitions: Path) -> list[str]:
    """What the key depends on besides the XML files: format, pymavlink, where XML is found."""
    return [_CACHE_FORMAT, pymavlink_version(), "2.0", str(_XML_DIR), str(definitions)]


def _stamp(module: Path, inputs: Inputs, definitions: Path) -> None:
    """Stamp *module* with the stat of its inputs and of the directories they came from."""
    _codegen_cache.write_stamp(module, inputs.key, _stamp_context(definitions),
                               [_XML_DIR, definitions, *inputs.sources],
                               expected=inputs.read_stats)


def _without_shipped(compat: bytes, shipped: dict[int, str],
                     shipped_enums: set[str] | frozenset[str] = frozenset()) -> bytes | None:
    """The compat XML without the messages and enums the shipped definitions have.

    None if no message is left; unchanged bytes when the shipped definitions have none of
    them.  A shipped message with one of our ids but another name is an error (the ids
    collide).  An enum is dropped whole (mavgen would merge it with the shipped one and
    find its entries twice).
    """
    import xml.etree.ElementTree as ET

    root = ET.fromstring(compat)
    messages = root.find("messages")
    if messages is None:
        return None
    removed = 0
    enums = root.find("enums")
    for enum in list(enums) if enums is not None else ():
        if enum.get("name", "") in shipped_enums:
            enums.remove(enum)
            removed += 1
    for message in list(messages):
        msg_id, name = int(message.get("id", "-1")), message.get("name", "")
        if msg_id not in shipped:
            continue
        if shipped[msg_id] != name:
            raise DialectError(f"shipped definitions use message id {msg_id} for "
                               f"{shipped[msg_id]}, {COMPAT_XML} for {name}")
        messages.remove(message)
        removed += 1
    if len(messages) == 0:
        return None
    return compat if removed == 0 else ET.tostring(root, encoding="utf-8")


def run_mavgen(
    inputs: Inputs, output: Path, *, validate: bool = True, strict_units: bool = False
) -> str:
    """Stage *inputs* in a temporary directory and run mavgen (Python, MAVLink 2).

    Writes the module to *output*, which must be named ``<DIALECT_NAME>.py``
    (mavgen derives the module's ``DIALECT`` from it), and returns mavgen's
    console output. Raises :class:`DialectError` with that output on failure.
    """
    if output.name != f"{DIALECT_NAME}.py":
        raise ValueError(f"output must be named {DIALECT_NAME}.py, not {output.name}")
    import io
    import tempfile

    from pymavlink.generator import mavgen, mavparse

    with tempfile.TemporaryDirectory(prefix="mavlink-dialect-xml-") as tmp:
        for name, data in inputs.files.items():
            (Path(tmp) / name).write_bytes(data)
        opts = mavgen.Opts(
            str(output),
            wire_protocol=mavparse.PROTOCOL_2_0,
            language="Python3",
            validate=validate,
            strict_units=strict_units,
        )
        log = io.StringIO()
        try:
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                ok = mavgen.mavgen(opts, [str(Path(tmp) / xml_path().name)])
        except SystemExit as exc:  # mavgen calls exit() on some errors
            ok = False
            if exc.code not in (None, 0, 1):
                log.write(f"{exc.code}\n")
        except mavparse.MAVParseError as exc:
            ok = False
            log.write(f"{exc}\n")
        # Report staged files by name rather than by their temporary path.
        text = log.getvalue().replace(str(Path(tmp)) + os.sep, "")
    if not ok or not output.is_file() or output.stat().st_size == 0:
        raise DialectError(f"mavgen failed for {xml_path()}:\n{text}")
    return text


def _user_cache_dir() -> Path:
    if sys.platform == "win32":  # pragma: no cover
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    elif sys.platform == "darwin":  # pragma: no cover
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "mavlink_dialect"


def _installed() -> bool:
    """Whether this package runs from a site directory (a wheel install), not a source tree."""
    return any(part in ("site-packages", "dist-packages") for part in _PACKAGE_CACHE.parts)


def cache_dirs() -> list[Path]:
    """Return the cache directories to try, in order.

    ``$MAVLINK_DIALECT_CACHE_DIR`` alone if set. From a source tree, the
    package's ``_generated/`` then the user cache directory
    (``~/.cache/mavlink_dialect``); from an installed copy the user cache first,
    so nothing that pip did not install is written into site-packages.
    """
    env = os.environ.get(CACHE_DIR_ENV)
    if env:
        return [Path(env)]
    if _installed():
        return [_user_cache_dir(), _PACKAGE_CACHE]
    return [_PACKAGE_CACHE, _user_cache_dir()]


def module_path(cache_dir: Path, inputs: Inputs) -> Path:
    """Location of the generated module for *inputs* in *cache_dir*."""
    return cache_dir / inputs.key / f"{DIALECT_NAME}.py"


def _prune(cache_dir: Path, keep: str, keep_stale: int = _KEEP_STALE) -> None:
    """Remove cache entries other than *keep*, except the *keep_stale* newest."""
    _codegen_cache.prune(cache_dir, keep, f"{DIALECT_NAME}.py", keep_stale)


def _generate_into(cache_dir: Path, inputs: Inputs, *, validate: bool) -> Path:
    import tempfile

    target = module_path(cache_dir, inputs)
    target.parent.mkdir(parents=True, exist_ok=True)
    if cache_dir == _PACKAGE_CACHE:
        ignore = cache_dir / ".gitignore"
        if not ignore.exists():
            ignore.write_text("# generated by mavlink_dialect; never commit\n*\n")
    # mavgen derives the module's DIALECT from the file name, so the temporary
    # file gets the final name inside a private directory next to the target.
    with tempfile.TemporaryDirectory(prefix=".tmp-", dir=target.parent) as tmp:
        staged = Path(tmp) / target.name
        run_mavgen(inputs, staged, validate=validate)
        os.replace(staged, target)
    _prune(cache_dir, inputs.key)
    return target


def generate(
    cache_dir: Path | str | None = None,
    *,
    definitions: Path | str | None = None,
    force: bool = False,
    validate: bool = True,
) -> Path:
    """Return the path of the generated module, generating it if needed.

    *cache_dir* defaults to :func:`cache_dirs` (the first writable one is
    used). *definitions* overrides the directory of the shipped MAVLink XML.
    With *force* the module is regenerated even if cached. An entry whose stamp
    matches the inputs' stat is returned without reading the XML.
    """
    defs = Path(definitions).resolve() if definitions is not None else definitions_dir()
    dirs = [Path(cache_dir)] if cache_dir is not None else cache_dirs()
    if not force:
        found = _codegen_cache.find_stamped(dirs, f"{DIALECT_NAME}.py", _stamp_context(defs))
        if found is not None:
            return found
    inputs = collect_inputs(defs)
    if not force:
        for directory in dirs:
            path = module_path(directory, inputs)
            if path.is_file():
                _stamp(path, inputs, defs)
                return path
    errors = []
    for directory in dirs:
        try:
            path = _generate_into(directory, inputs, validate=validate)
            _stamp(path, inputs, defs)
            return path
        except OSError as exc:
            errors.append(f"{directory}: {exc}")
    raise DialectError("no writable cache directory: " + "; ".join(errors))


def load(
    cache_dir: Path | str | None = None,
    *,
    definitions: Path | str | None = None,
    module_name: str = MODULE_NAME,
) -> ModuleType:
    """Generate the bindings if needed and import them as *module_name*.

    The module is not registered in :data:`sys.modules`; the caller decides.
    """
    path = generate(cache_dir, definitions=definitions)
    _codegen_cache.precompile(path)
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise DialectError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def check(definitions: Path | str | None = None) -> list[str]:
    """Validate the dialect; return a list of problems (empty when valid).

    See :func:`mavlink_dialect._codegen_check.check_dialect`.
    """
    from ._codegen_check import check_dialect

    return check_dialect(definitions)


def clean(cache_dir: Path | str | None = None) -> list[Path]:
    """Remove cache entries other than the current one; return those removed."""
    inputs = collect_inputs()
    removed = []
    for directory in [Path(cache_dir)] if cache_dir is not None else cache_dirs():
        if not directory.is_dir():
            continue
        before = {p for p in directory.iterdir() if p.is_dir()}
        _prune(directory, inputs.key, keep_stale=0)
        removed += sorted(p for p in before if not p.exists())
    return removed
