"""Command line: ``python -m rover_slip_loc.bags {info,recover} PATH``."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rover_slip_loc.bags.reader import topic_infos
from rover_slip_loc.bags.recover import recover
from rover_slip_loc.errors import BagError



def main(argv: Sequence[str] | None = None) -> int:
    """``info`` lists a bag's topics; ``recover`` repairs a bag whose writer was killed."""
    parser = argparse.ArgumentParser(prog="python -m rover_slip_loc.bags", description=main.__doc__)
    parser.add_argument("command", choices=("info", "recover"))
    parser.add_argument("path", type=Path, help="bag directory")
    options = parser.parse_args(argv)
    try:
        if options.command == "recover":
            counts = recover(options.path)
            print(f"{options.path}: {sum(counts.values())} messages recovered")
        infos = topic_infos(options.path)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for info in infos.values():
        print(f"{info.name}  {info.msgtype}  {info.message_count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
