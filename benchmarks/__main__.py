"""``python -m benchmarks [all|allocation|model|robots|env|envelope] [--quick]`` from a checkout."""

import argparse

from benchmarks.run import WHAT, run_benchmarks

parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
parser.add_argument("what", nargs="?", default="all", choices=WHAT)
parser.add_argument("--quick", action="store_true", help="fewer repeats, smaller grids")
args = parser.parse_args()
print(run_benchmarks(args.what, quick=args.quick))
