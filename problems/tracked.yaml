# A tracked run: the first 10 s of the Fig. 3 fish from rest, as an overhead camera at 200 Hz
# sees it (tracks/fig3_10s_200hz.csv, 2001 rows t,X,Y, noise 0.5 mm).  Which tail, within the
# stall bounds, swims it?  The free tail law (a cubic B-spline) from rest; the track is
# smoothed (GCV).  This is the speed benchmark's tracked path (benchmarks/run.py).
# From rest the Fig. 3 fish first moves slightly backwards: no forward-swimming constraint.
# The track starts with the fish at rest on the path, its servo starting the stroke at once:
# no run-up (runup_s: 0), the tail law as it is from t = 0.
name: tracked
horizon_s: 10
initial_state: rest
runup_s: 0
fish: {C_D: 2.44}
path: {type: csv, file: tracks/fig3_10s_200hz.csv, fit: smooth}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: free}
forward_only: false
