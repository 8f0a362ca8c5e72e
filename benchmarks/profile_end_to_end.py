"""Profile the end-to-end job with cProfile and print where the time goes.

    python benchmarks/profile_end_to_end.py [--frames N] [--size WxH] [--top K] [--out FILE.prof]

Runs :func:`bench_end_to_end.run` (the 100k-face tube into the 100k-face gear, rendered to
PNGs) under cProfile, then prints the functions with the most cumulative and own time.
Rendering runs partly in worker threads, which cProfile does not see: its wall time is
reported by the run itself.
"""

import argparse
import cProfile
import pstats
import sys

import morph
from bench_end_to_end import run


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--top", type=int, default=15)
    parser.add_argument("--out", default=None, help="also save the raw profile (for snakeviz and the like)")
    args = parser.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    profile = cProfile.Profile()
    record = profile.runcall(run, args.frames, size, morph.device.resolve(), False)
    print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in record.items()})
    stats = pstats.Stats(profile, stream=sys.stdout).strip_dirs()
    stats.sort_stats("cumulative").print_stats(args.top)
    stats.sort_stats("tottime").print_stats(args.top)
    if args.out:
        stats.dump_stats(args.out)
    return record


if __name__ == "__main__":
    main()
