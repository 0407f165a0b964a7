# A straight line at 2 cm/s: which sinusoid (6) at 1 Hz swims it?  The fish is put at rest
# 0.1 m behind the line's start, facing along it; a run-up (runup_s: auto) brings it onto the line.
# Expected: feasible with an offset near zero (a symmetric stroke swims straight).
name: line
horizon_s: 20
initial_state: {X: -0.1, Y: 0.0, psi_deg: 0}
path: {type: line, start: [0.0, 0.0], heading_deg: 0, speed: 0.02}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
