"""Benchmark of the batched filters (issue 20, item 3): a campaign route's seeds stepped as one
batch of each estimator against the same seeds stepped one at a time, in the same process.

For each route of ``--routes`` (route seeds from ``--first-route``, default 1000) and the noise
seeds ``--first-seed ..`` (``--seeds`` of them): the truth once, then the three estimators over
every seed, batched (:func:`~rover_sim.studies.localization_study.run_seeds`) and unbatched
(``batched=False``: a batch of one per seed, the node's filter), alternating route by route so
that both see the same machine load. Prints the seconds per run of each, their ratio, and the
largest difference between the two routes' summaries (the same numbers, to rounding).

    .venv/bin/python benchmarks/bench_campaign.py [--routes 2] [--seeds 20]
"""
from __future__ import annotations

import argparse
import time

from rover_sim.studies.localization_campaign import CampaignSettings, run_route
from rover_sim.world.sensors import DEFAULT_SENSOR_SET, load_sensor_set


def largest_difference(a, b) -> float:
    """The largest absolute difference between the numbers of two equal-shaped JSON values."""
    if isinstance(a, dict):
        return max((largest_difference(a[k], b[k]) for k in a), default=0.0)
    if isinstance(a, list):
        return max((largest_difference(x, y) for x, y in zip(a, b, strict=True)), default=0.0)
    if isinstance(a, bool) or not isinstance(a, (int, float)):
        assert a == b, (a, b)
        return 0.0
    return abs(a - b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--routes", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-route", type=int, default=1000)
    parser.add_argument("--first-seed", type=int, default=1000)
    args = parser.parse_args()
    noise = load_sensor_set(DEFAULT_SENSOR_SET)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    wall = {True: 0.0, False: 0.0}
    difference = 0.0
    for route in range(args.first_route, args.first_route + args.routes):
        results = {}
        for batched in (True, False):
            start = time.perf_counter()
            results[batched] = run_route(route, seeds, CampaignSettings(noise, batched=batched))
            wall[batched] += time.perf_counter() - start
        difference = max(difference, largest_difference(results[True]["results"]["summary"], results[False]["results"]["summary"]))
    runs = args.routes * args.seeds
    print(f"{args.routes} routes x {args.seeds} seeds, paper sensors, one process (truth included in each)")
    print(f"batched (a route's seeds one batch): {wall[True] / runs:.3f} s per run")
    print(f"unbatched (one seed at a time):      {wall[False] / runs:.3f} s per run  (ratio {wall[False] / wall[True]:.2f}x)")
    print(f"largest difference between the routes' summaries: {difference:.3g}")


if __name__ == "__main__":
    main()
