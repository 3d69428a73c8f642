"""``python -m mavlink_dialect --check``: schema, strict units and id range of the dialect.

Kept apart from the generation code that every process imports; reads the dialect's
settings from :mod:`mavlink_dialect._codegen` at call time (tests patch its XML directory).
"""

from __future__ import annotations

import importlib.util
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from . import _codegen


def check_dialect(definitions: Path | str | None = None) -> list[str]:
    """Validate the dialect; return a list of problems (empty when valid).

    Runs mavgen with XSD validation and strict MAVLink units (needs lxml), then checks
    the generated module: our message ids lie in
    :data:`~mavlink_dialect._codegen.MSG_ID_RANGE` and PROTOCOL_VERSION has id 300 and
    CRC_EXTRA 217.
    """
    try:
        import lxml.etree  # noqa: F401
    except ImportError:
        return ["lxml is required for XML schema validation"]
    try:
        inputs = _codegen.collect_inputs(Path(definitions) if definitions is not None else None)
    except _codegen.DialectError as exc:
        return [str(exc)]
    problems = []
    ids = _codegen.MSG_ID_RANGE
    with tempfile.TemporaryDirectory(prefix="mavlink-dialect-check-") as tmp:
        output = Path(tmp) / f"{_codegen.DIALECT_NAME}.py"
        try:
            log = _codegen.run_mavgen(inputs, output, validate=True, strict_units=True)
        except _codegen.DialectError as exc:
            return [str(exc)]
        ours = {
            element.get("name")
            for name, data in inputs.files.items()
            if (_codegen.xml_dir() / name).is_file()
            for element in ET.fromstring(data).iter()
        } - {None}
        problems += [
            line for line in log.splitlines() if "invalid" in line and line.split()[0] in ours
        ]
        spec = importlib.util.spec_from_file_location(f"_{_codegen.DIALECT_NAME}_check", output)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    root = ET.fromstring(inputs.files[_codegen.xml_path().name])
    for message in root.iter("message"):
        msg_id = int(message.get("id", "-1"))
        if msg_id not in ids:
            problems.append(f"{message.get('name')}: id {msg_id} outside "
                            f"{ids.start}-{ids.stop - 1}")
    pv = module.mavlink_map.get(300)
    if pv is None or pv.msgname != "PROTOCOL_VERSION":
        problems.append("PROTOCOL_VERSION (id 300) missing")
    elif pv.crc_extra != 217:
        problems.append(f"PROTOCOL_VERSION CRC_EXTRA is {pv.crc_extra}, expected 217")
    return problems
