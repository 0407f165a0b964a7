"""fishocp from Python: load a problem, solve it, look at the tail, export the servo frames,
plot, and write the result folder.  Run from the repository root:

    .venv/bin/python examples/quickstart.py [OUT_DIR]

The problem is the paper's circle (problems/circle.yaml), shortened to 6 s so that the example
runs in a few seconds; a dict with the keys of a problem file works as well as a path.
"""
import sys
from pathlib import Path

import numpy as np

import fishocp

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/quickstart")

# 1. a problem: the file's keys as a dict (or fishocp.load_problem("problems/circle.yaml"))
problem = fishocp.load_problem({
    "name": "quickstart",
    "horizon_s": 6,
    "initial_state": "free",
    "path": {"type": "circle", "radius": 0.3413, "speed": 0.0206},
    "tail": {"stall_deg": 30,
             "law": {"type": "sinusoid", "offset_deg": "free", "amplitude_deg": "free",
                     "frequency_hz": 1.0, "phase_deg": "free"}},
})

# 2. the verdict: in memory, nothing written, nothing printed
result = fishocp.solve(problem)
print(f"{result.status}: largest deviation {result.max_deviation_m * 1e3:.2f} mm "
      f"(tolerance {problem.tolerance_m * 1e3:g} mm)")
print(result.message)

# 3. the tail law: the paper's stroke (6) with the offset and amplitude it chose
tail = result.tail
print(f"tail: theta0 = {tail.offset_deg:.2f} deg, A = {tail.amplitude_deg:.2f} deg, "
      f"f = {tail.frequency_hz:g} Hz")
t = np.linspace(0, problem.horizon_s, 601)
s = result.sample(["X", "Y", "X_desired", "Y_desired"], grid=t)   # result.names has them all
gap = np.hypot(s["X"] - s["X_desired"], s["Y"] - s["Y_desired"])
print(f"sampled at {len(t)} times: largest gap {gap.max() * 1e3:.2f} mm")

# 4. the servo frames the firmware gets (the ones the verdict was certified on)
t_f, theta_deg = fishocp.servo_frames(result, rate_hz=50)
print(f"{len(t_f)} frames at 50 Hz, theta {theta_deg.min():.1f} ... {theta_deg.max():.1f} deg")

# 5. figures (matplotlib figures; nothing is shown)
figs = fishocp.plot(result)
print("figures:", ", ".join(sorted(figs)))

# 6. the folder `fishocp solve` would write
fishocp.write_results(result, out)
print("written:", ", ".join(sorted(p.name for p in out.iterdir())))
