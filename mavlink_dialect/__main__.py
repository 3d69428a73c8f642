"""Command line: ``python -m mavlink_dialect [--check | --clean] [--force]``."""

from __future__ import annotations

import argparse
import sys

from ._codegen import DIALECT_NAME, DialectError, check, clean, generate, xml_path


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m mavlink_dialect",
        description=f"(Re)generate the pymavlink bindings of the {DIALECT_NAME} dialect "
        "and print where the module is.",
    )
    action = parser.add_mutually_exclusive_group()
    action.add_argument(
        "--check", action="store_true", help="validate the XML (schema, strict units, id range)"
    )
    action.add_argument("--clean", action="store_true", help="remove stale cached modules")
    parser.add_argument("--force", action="store_true", help="regenerate even if cached")
    parser.add_argument("--cache-dir", help="cache directory (default: package or user cache)")
    args = parser.parse_args(argv)

    try:
        if args.check:
            problems = check()
            for problem in problems:
                print(f"error: {problem}", file=sys.stderr)
            if not problems:
                print(f"{xml_path()}: OK")
            return 1 if problems else 0
        if args.clean:
            for path in clean(args.cache_dir):
                print(f"removed {path}")
            return 0
        print(generate(args.cache_dir, force=args.force))
    except DialectError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
