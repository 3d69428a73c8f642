"""Command line: ``python -m mavlink_dialect [--check | --clean | --install [DIR]] [--force]``.

``--install`` copies the generated module where pymavlink's stock tools look for a dialect
(``pymavlink.dialects.v20``: the installed pymavlink's ``dialects/v20/``, or DIR), so that
``mavlogdump.py --dialect bounded_attitude LOG`` (or ``MAVLINK20=1
MAVLINK_DIALECT=bounded_attitude`` for mavutil) decodes BA_* messages.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from ._codegen import DIALECT_NAME, DialectError, check, clean, generate, xml_path
from .cliargs import CliParser

PROG = "mavlink_dialect"  # errors: "mavlink_dialect: error: ...", as the other tools


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit status."""
    parser = CliParser(
        prog=PROG,
        description=f"(Re)generate the pymavlink bindings of the {DIALECT_NAME} dialect "
        "and print where the module is.",
    )
    action = parser.add_mutually_exclusive_group()
    action.add_argument(
        "--check", action="store_true", help="validate the XML (schema, strict units, id range)"
    )
    action.add_argument("--clean", action="store_true", help="remove stale cached modules")
    action.add_argument("--install", nargs="?", const="", metavar="DIR",
                        help="copy the module where pymavlink's tools find it (default: the "
                        "installed pymavlink's dialects/v20/) and print its path")
    parser.add_argument("--force", action="store_true", help="regenerate even if cached")
    parser.add_argument("--cache-dir", metavar="DIR",
                        help="cache directory (default: package or user cache)")
    args = parser.parse_args(argv)

    try:
        if args.check:
            problems = check()
            for problem in problems:
                print(f"{PROG}: error: {problem}", file=sys.stderr)
            if not problems:
                print(f"{xml_path()}: OK")
            return 1 if problems else 0
        if args.clean:
            for path in clean(args.cache_dir):
                print(f"removed {path}")
            return 0
        module = generate(args.cache_dir, force=args.force)
        if args.install is not None:
            import pymavlink  # noqa: PLC0415 (only this action needs it)

            where = Path(args.install or Path(pymavlink.__file__).parent / "dialects" / "v20")
            try:
                module = Path(shutil.copyfile(module, where / f"{DIALECT_NAME}.py"))
            except OSError as exc:
                print(f"{PROG}: error: cannot install the dialect module: {exc}",
                      file=sys.stderr)
                return 1
        print(module)
    except DialectError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
