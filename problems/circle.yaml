# The circle the paper's fish swims: the steady circle that `fishocp simulate
# problems/paper_fig3.yaml` measures for the Fig. 3 tail law (R = 0.3413 m, progression speed
# 0.0206 m/s, counter-clockwise; see results/paper_fig3/summary.json).  A geometric circle at
# constant speed; the fish wiggles about it at the tail frequency.
# Question: with the paper's sinusoidal tail law (6) at 1 Hz, which offset and amplitude make the
# fish swim this circle?
# Where to put the fish: at rest at X = -0.1 m, Y = -0.3413 m, heading +X (psi 0), tail
# straight: 0.1 m behind the circle's start (0, -0.3413), facing along it.  The servo file
# starts there; the run-up (runup_s: auto, the shortest that is certified) brings the fish onto
# the circle, and the circle's own clock starts when the run-up ends.
# Expected: feasible, theta0 ~ -9.5 deg and A ~ 15.5 deg (the paper's Fig. 5).
name: circle
horizon_s: 20
initial_state: {X: -0.1, Y: -0.3413, psi_deg: 0}
tolerance_m: 0.01
path: {type: circle, center: [0.0, 0.0], radius: 0.3413, speed: 0.0206, direction: ccw,
       start_angle_deg: -90}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
output: {rate_hz: 100}
