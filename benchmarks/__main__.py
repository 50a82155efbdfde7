"""``python -m benchmarks [all|allocation|model|robots|env|envelope|scale] [--quick]``."""

import argparse

from benchmarks.run import WHAT, run_benchmarks

parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
parser.add_argument("what", nargs="?", default="all", choices=WHAT)
parser.add_argument("--quick", action="store_true", help="fewer repeats, smaller grids")
parser.add_argument("--plot", default=None, help="scale: write the log-log plot here (PNG)")
args = parser.parse_args()
print(run_benchmarks(args.what, quick=args.quick, plot=args.plot))
