# A path drawn in the tank without its timing: an S through five points (0.63 m along the
# curve), timing free, so the tool chooses how fast the fish goes along it (within
# path.speed_range, reaching the end within horizon_s of the run-up's end).  The free tail.
# Where to put the fish: at rest 0.1 m behind the first point, facing along the curve (X =
# -0.0815 m, Y = -0.0580 m, heading 35.4 deg: the curve's start tangent); the run-up
# (runup_s: auto) brings it onto the curve.
# Expected: feasible; solution.csv's s_m is where along the curve the fish should be.
name: s_curve
horizon_s: 30
initial_state: {X: -0.0815, Y: -0.0580, psi_deg: 35.4}
path:
  type: waypoints
  timing: free
  points: [[0.0, 0.0], [0.15, 0.04], [0.3, 0.0], [0.45, -0.04], [0.6, 0.0]]
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: free}
