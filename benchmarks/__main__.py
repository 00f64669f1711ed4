"""`python -m benchmarks [--quick] [--only plan|smoothing|transport]`."""

from __future__ import annotations

import argparse

from benchmarks.plan import run

ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
ap.add_argument("--quick", action="store_true", help="fewer repetitions")
ap.add_argument("--only", choices=("plan", "smoothing", "transport"), default=None)
args = ap.parse_args()
run(quick=args.quick, only=args.only)
