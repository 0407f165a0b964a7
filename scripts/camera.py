"""Stand-in for the overhead camera: sample a `fishocp simulate` result's centre of mass.

RESULT_DIR/trajectory.csv (the output grid) is interpolated (cubic spline) at the camera's frame
times, Gaussian noise is added, and the track is written as a tracker writes it (``t,X,Y``):

    python scripts/camera.py results/paper_fig3_identified --out problems/tracks/fig3_experiment.csv
"""
import argparse
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("result_dir", type=Path)
ap.add_argument("--rate", type=float, default=30.0, help="camera frame rate [Hz]")
ap.add_argument("--noise", type=float, default=1e-3, help="tracking noise (std) [m]")
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--out", type=Path, required=True)
args = ap.parse_args()

d = np.loadtxt(args.result_dir / "trajectory.csv", delimiter=",", skiprows=1, comments="#")
t = np.arange(0.0, d[-1, 0] + 1e-9, 1.0 / args.rate)
rng = np.random.default_rng(args.seed)
X = CubicSpline(d[:, 0], d[:, 1])(t) + rng.normal(0.0, args.noise, t.size)
Y = CubicSpline(d[:, 0], d[:, 2])(t) + rng.normal(0.0, args.noise, t.size)
args.out.parent.mkdir(parents=True, exist_ok=True)
args.out.write_text(f"# stand-in camera track of {args.result_dir}: {args.rate:g} Hz, noise "
                    f"{args.noise:g} m, seed {args.seed}\nt,X,Y\n" +
                    "".join(f"{a:.4f},{b:.5f},{c:.5f}\n" for a, b, c in zip(t, X, Y)),
                    encoding="utf-8")
print(f"{t.size} samples -> {args.out}")
