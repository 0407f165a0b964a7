"""Stand-in for the tank and its camera: a "tracked run" of a solve's servo frames.

The servo frames of RESULT_DIR/servo.csv, executed as the servo model says (a not-a-knot
cubic spline through them), drive the direct dynamics of a fish whose parameters differ from
the plan's (``--fish KEY=VALUE``, e.g. ``C_D=2.074``) from the plan's first state; the centre
of mass is sampled at the camera rate with Gaussian noise and written as a tracker writes it
(``t,X,Y``).  Used to walk the experiment loop in the README without a tank.

    python scripts/tank_run.py results/tank_wall --fish C_D=2.074 --out problems/tracks/run.csv
"""
import argparse
import json
from pathlib import Path

import numpy as np

from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from fishocp.model.servo import servo_law
from fishocp.sim.simulate import simulate

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("result_dir", type=Path)
ap.add_argument("--fish", action="append", default=[], metavar="KEY=VALUE")
ap.add_argument("--rate", type=float, default=30.0, help="camera frame rate [Hz]")
ap.add_argument("--noise", type=float, default=1e-3, help="tracking noise (std) [m]")
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--out", type=Path, required=True)
args = ap.parse_args()

summary = json.loads((args.result_dir / "summary.json").read_text())
frames = np.loadtxt(args.result_dir / "servo.csv", delimiter=",", skiprows=1, comments="#")
fish = {**summary["fish"], **{k: float(v) for k, v in (a.split("=") for a in args.fish)}}
t = np.arange(0.0, frames[-1, 0] + 1e-9, 1.0 / args.rate)
t = t[t <= summary["horizon_s"] + 1e-9]
sim = simulate(FishModel(FishParams(**fish)), servo_law(frames[:, 0], np.radians(frames[:, 1])),
               summary["initial_state"], t)
assert sim.success, sim.message
rng = np.random.default_rng(args.seed)
X = sim.x[:, 0] + rng.normal(0.0, args.noise, t.size)
Y = sim.x[:, 1] + rng.normal(0.0, args.noise, t.size)
args.out.parent.mkdir(parents=True, exist_ok=True)
args.out.write_text(f"# stand-in tracked run of {args.result_dir} with fish {args.fish}, "
                    f"{args.rate:g} Hz, noise {args.noise:g} m, seed {args.seed}\n"
                    "t,X,Y\n" + "".join(f"{a:.4f},{b:.5f},{c:.5f}\n" for a, b, c in zip(t, X, Y)),
                    encoding="utf-8")
print(f"{t.size} samples -> {args.out}")
