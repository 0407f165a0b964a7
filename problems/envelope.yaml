# The envelope of circles this fish can swim with the paper's tail law (6) at 1 Hz (offset,
# amplitude and phase chosen by the solver), the fish already swimming: which radius at which
# speed.  A base case for `fishocp sweep`; the envelope is
#   fishocp sweep problems/envelope.yaml --vary path.radius=0.05:0.55:11 --vary path.speed=0.01:0.04:7
# (results/envelope-sweep/, README "Studies").  A 10 s stretch of each circle is checked, with 3
# starts per case: an infeasible case is evidence from a local search (README "What a verdict
# means").  problems/envelope_free.yaml is the same with the free-form tail.
name: envelope
horizon_s: 10
initial_state: free
tolerance_m: 0.01
path: {type: circle, radius: 0.3413, speed: 0.0206}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
method: {starts: 3, time_budget_s: 300}
