# A path with corners: three straight legs of 0.4 m at 2 cm/s (20 s each) joined by a 45 deg
# left and a 45 deg right corner (waypoints joined by straight segments).  No fish turns on
# the spot: the question is where the path cannot be followed, and what the closest swimmable
# path is.  The stroke (6) at 1 Hz steers by a slowly varying offset (B-spline, 2 s
# breakpoints), amplitude and phase free.  Expected: infeasible at the two corners: the best
# mean-square plan leaves the path there only (the message says where); the plan the verdict
# gives (its servo file) is the one of the smallest worst-case deviation, which spreads it
# along the path (outside_tolerance in the summary lists its spans).
# The fish is already swimming (initial_state: free): the question is the corners.
name: corner
horizon_s: 60
initial_state: free
path:
  type: waypoints
  fit: linear
  points: [[0, 0.0, 0.0], [20, 0.4, 0.0], [40, 0.68284, 0.28284], [60, 1.08284, 0.28284]]
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: varying, amplitude_deg: free, frequency_hz: 1.0,
        phase_deg: free, knot_spacing_s: 2}
