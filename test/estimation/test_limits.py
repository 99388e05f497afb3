"""rover_slip_loc.estimation.limits: the rover config's input rules, on their own."""
from __future__ import annotations

import numpy as np

from rover_slip_loc.estimation.limits import InputLimits


def test_numbers_below_zero_below_are_read_as_zero_and_the_rest_unchanged():
    """The one rule for every input (issue 18): magnitudes below ``zero_below`` (1e-12:
    subnormals, rates no encoder resolves) are 0; a number at or above it is kept bit for bit."""
    limits = InputLimits.load()
    tiny = np.array([5e-324, -1e-310, 1e-13, -9.99e-13])
    np.testing.assert_array_equal(limits.as_read(tiny), np.zeros(4))
    kept = np.array([limits.zero_below, -limits.zero_below, 0.0779, -3.711, 1e300])
    np.testing.assert_array_equal(limits.as_read(kept), kept)
