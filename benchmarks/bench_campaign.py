"""Benchmark of the batched filters (issue 20, item 3): a campaign task's routes and seeds stepped
as one batch of each estimator against the same runs stepped one at a time, in the same process.

The routes ``--routes`` (route seeds from ``--first-route``, default 1000) and the noise seeds
``--first-seed ..`` (``--seeds`` of them): batched, every run of every route one batch
(:func:`~rover_sim.studies.localization_campaign.run_routes`, a campaign's task), then unbatched
(``batched=False``: a batch of one per run, the node's filter), each with its routes' truths.
Prints the seconds per run of each, their ratio, and the largest difference between the routes'
summaries (the same numbers, to rounding).

    .venv/bin/python benchmarks/bench_campaign.py [--routes 2] [--seeds 10]
"""
from __future__ import annotations

import argparse
import time

from rover_sim.studies.localization_campaign import CampaignSettings, run_routes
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
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-route", type=int, default=1000)
    parser.add_argument("--first-seed", type=int, default=1000)
    args = parser.parse_args()
    noise = load_sensor_set(DEFAULT_SENSOR_SET)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    routes = list(range(args.first_route, args.first_route + args.routes))
    wall, results = {}, {}
    for batched in (True, False):
        start = time.perf_counter()
        results[batched] = run_routes(routes, seeds, CampaignSettings(noise, batched=batched))
        wall[batched] = time.perf_counter() - start
    difference = max(largest_difference(a["results"]["summary"], b["results"]["summary"]) for a, b in zip(results[True], results[False]))
    runs = args.routes * args.seeds
    print(f"{args.routes} routes x {args.seeds} seeds, paper sensors, one process (truth included in each)")
    print(f"batched (every run one batch):       {wall[True] / runs:.3f} s per run")
    print(f"unbatched (one seed at a time):      {wall[False] / runs:.3f} s per run  (ratio {wall[False] / wall[True]:.2f}x)")
    print(f"largest difference between the routes' summaries: {difference:.3g}")


if __name__ == "__main__":
    main()
