"""Sweep throughput: runs per second in this process, on one and on two Dask workers (a local
cluster, started before the clock runs), and the scaling efficiency of two against one.

    ./dmr bench sweep [--runs N] [--duration S]
"""

import argparse
import tempfile
import time
from pathlib import Path

from dmr_bringup.cluster import dask_client
from dmr_bringup.sweep import execute, plan


def spec(runs: int, duration: float) -> dict:
    return {"scenario": "trial1_sinusoid", "controllers": ["robust"], "seeds": runs, "duration": duration, "grid": {"plant.m2": [0.55]}}


def timed(sweep, client) -> float:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        execute(sweep, Path(out), client, progress=False)
        return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--duration", type=float, default=20.0)
    args = parser.parse_args()
    sweep = plan(spec(args.runs, args.duration))
    serial = timed(sweep, None)
    rates = {}
    for n in (1, 2):
        with dask_client(workers=n) as client:
            client.submit(sum, [1]).result()  # workers up
            rates[n] = args.runs / timed(sweep, client)
    print(f"sweep of {args.runs} runs of {args.duration:g} s (library loop, particle filter)")
    print(f"  in this process:  {args.runs / serial:6.2f} runs/s")
    print(f"  1 Dask worker:    {rates[1]:6.2f} runs/s")
    print(f"  2 Dask workers:   {rates[2]:6.2f} runs/s; scaling efficiency {rates[2] / (2 * rates[1]):.0%}")


if __name__ == "__main__":
    main()
