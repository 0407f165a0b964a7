# The envelope of circles this fish can swim with a free-form tail (any C2 profile within the
# stall and servo limits), the fish already swimming: which radius at which
# speed.  A base case for `fishocp sweep`; the envelope is
#   fishocp sweep problems/envelope_free.yaml --vary path.radius=0.05:0.55:11 --vary path.speed=0.01:0.04:7
# (results/envelope_free-sweep/, README "Studies").  A 10 s stretch of each circle is checked, with 3
# starts per case: an infeasible case is evidence from a local search (README "What a verdict
# means").  problems/envelope.yaml is the same with the sinusoid law.
name: envelope_free
horizon_s: 10
initial_state: free
tolerance_m: 0.01
path: {type: circle, radius: 0.3413, speed: 0.0206}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: free}
method: {starts: 3, time_budget_s: 300}
