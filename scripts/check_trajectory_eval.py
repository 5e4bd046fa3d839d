#!/usr/bin/env python3
"""`vinept eval trajectory EST --gt REF` against evo, as a user of evo runs it: `evo_ape tum REF
EST` with no alignment flag (no -a, no -s), its RMSE of the translation error (3-D) set beside
vinept's horizontal and vertical RMSE, whose root-sum-square is the same statistic.

Both TUM files need only to be in one frame: vinept writes its trajectory.tum in the ENU frame of
the recording's first fix, and the simulator's `<name>_trajectory.tum` is written in the same one
(the datum comment lines are equal; evo skips them). evo pairs each estimated pose with the
reference pose nearest in time (within its default 0.01 s), where vinept interpolates the
reference; the simulator's truth is at every IMU step (100 Hz), so the pair is at most 5 ms
apart and the two RMSEs differ by what the rover moves in that time: --tolerance, 0.01 m by
default. Exit status 1 when they differ by more, or when the datum lines differ.

    check_trajectory_eval.py --vinept target/release/vinept REF.tum EST.tum

Environment: python3 -m venv ~/.cache/vinept/eval-venv &&
~/.cache/vinept/eval-venv/bin/pip install --require-hashes -r scripts/eval-requirements.txt
"""

import argparse
import json
import math
import os
import re
import subprocess
import sys


def datum_line(path):
    with open(path) as f:
        first = f.readline().strip()
    return first if first.startswith("#") else None


def evo_ape_rmse(reference, estimate):
    """The RMSE `evo_ape tum` prints, run as a command beside this interpreter."""
    evo_ape = os.path.join(os.path.dirname(sys.executable), "evo_ape")
    run = subprocess.run([evo_ape, "tum", reference, estimate], capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"evo_ape failed:\n{run.stdout}{run.stderr}")
    match = re.search(r"^\s*rmse\s+([0-9.eE+-]+)", run.stdout, re.MULTILINE)
    if not match:
        sys.exit(f"no rmse in evo_ape's output:\n{run.stdout}")
    return float(match.group(1)), run.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("reference")
    ap.add_argument("estimate")
    ap.add_argument("--vinept", default="target/release/vinept")
    ap.add_argument("--tolerance", type=float, default=0.01, help="largest |evo - vinept| RMSE, m")
    args = ap.parse_args()

    same_frame = datum_line(args.reference) == datum_line(args.estimate)
    print(f"datum lines: {'equal' if same_frame else 'DIFFERENT'}\n  {datum_line(args.reference)}\n  {datum_line(args.estimate)}")
    evo, output = evo_ape_rmse(args.reference, args.estimate)
    print(output.strip())
    run = subprocess.run([args.vinept, "eval", "trajectory", args.estimate, "--gt", args.reference, "--json"], capture_output=True, text=True, check=True)
    v = json.loads(run.stdout)
    vinept = math.hypot(v["horizontal_rmse"], v["vertical_rmse"])
    print(f"vinept eval trajectory: horizontal RMSE {v['horizontal_rmse']:.4f} m, vertical {v['vertical_rmse']:.4f} m, 3-D {vinept:.4f} m over {v['poses']} poses")
    print(f"evo_ape tum (no alignment): RMSE {evo:.4f} m; difference {abs(evo - vinept):.4f} m (tolerance {args.tolerance} m)")
    if not same_frame or abs(evo - vinept) > args.tolerance:
        sys.exit(1)


if __name__ == "__main__":
    main()
