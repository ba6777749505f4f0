"""``python -m dqtool.rig.rules --docs [--write FILE]``: print the rule reference, or write it into FILE."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .docs import reference, replace_reference


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dqtool.rig.rules", description=__doc__)
    parser.add_argument("--docs", action="store_true", required=True, help="generate the rule reference")
    parser.add_argument("--write", metavar="FILE", help="replace the generated block of FILE instead of printing")
    args = parser.parse_args(argv)
    generated = reference()
    if not args.write:
        sys.stdout.write(generated)
        return 0
    path = Path(args.write)
    try:
        path.write_text(replace_reference(path.read_text(encoding="utf-8"), generated), encoding="utf-8")
    except (OSError, ValueError) as error:
        print(f"{path}: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
