# A circle of 8 cm radius at 2 cm/s: far tighter than the fish can turn with its tail inside
# +-30 deg (the paper's stroke turns on a 34 cm circle).  Expected: infeasible, with the closest
# path the fish can swim with the paper's stroke (6) at 1 Hz, offset, amplitude and phase free,
# pressed against the stall bound.  The fish is already swimming (initial_state: free): the
# question is the circle, not how the fish gets onto it.
name: tight_circle
horizon_s: 15
initial_state: free
path: {type: circle, center: [0.0, 0.0], radius: 0.08, speed: 0.02, direction: ccw}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
