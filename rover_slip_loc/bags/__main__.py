"""Command line: ``python -m rover_slip_loc.bags info BAG`` and
``python -m rover_slip_loc.bags recover BAG [--out NEW_BAG]``.

Exit codes: 0 done; 2 the bag cannot be read (``info``) or repaired (``recover``), with one
line on stderr saying why; the input bag is never modified.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rover_slip_loc.bags.reader import topic_infos
from rover_slip_loc.bags.recover import recover
from rover_slip_loc.errors import BagError

EXIT_BAD_BAG = 2


def main(argv: Sequence[str] | None = None) -> int:
    """``info`` lists a bag's topics; ``recover`` writes what is intact of a damaged or
    unfinished bag into a new bag."""
    parser = argparse.ArgumentParser(prog="python -m rover_slip_loc.bags", description=main.__doc__)
    parser.add_argument("command", choices=("info", "recover"))
    parser.add_argument("path", type=Path, help="bag directory (recover: or one .mcap file)")
    parser.add_argument(
        "--out", type=Path, default=None,
        help="recover: the new bag directory (must not exist; default <bag>_recovered beside it)",
    )
    options = parser.parse_args(argv)
    if options.out is not None and options.command != "recover":
        parser.error("--out is an option of recover")
    try:
        if options.command == "recover":
            report = recover(options.path, options.out)
            print("\n".join(report.lines()))
            return 0
        infos = topic_infos(options.path)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_BAG
    for info in infos.values():
        print(f"{info.name}  {info.msgtype}  {info.message_count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
