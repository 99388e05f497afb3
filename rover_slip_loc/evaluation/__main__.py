"""``python -m rover_slip_loc.evaluation BAG``: the ``evaluate`` command without a scenario map."""
from __future__ import annotations

import sys

from rover_slip_loc.evaluation.report import main

if __name__ == "__main__":
    sys.exit(main())
