# The paper's Fig. 4/5 experiment: the desired path is the Fig. 3 simulation's path
# (paper_inverse_path.csv, see its header), the tail frequency 1 Hz.  The closed-form inverse
# (27), (23), (24) must return the undamped oscillation theta0 = -9.5 deg, A = 15.5 deg, f = 1 Hz.
# The fish starts from rest, heading along X.  The horizon is 10 s: the forward integration of
# (27) amplifies heading errors (see psi_sensitivity in the summary), so longer horizons are
# better solved by collocation (`fishocp solve`).
name: paper_inverse
horizon_s: 10
initial_state: rest
tail:
  stall_deg: 30
  frequency_hz: 1.0
  phase_deg: 0
  law: {type: free}
path: {type: csv, file: paper_inverse_path.csv}
method: {sign: frequency}
# From rest the Fig. 3 fish first moves slightly backwards (v_cx down to -0.3 mm/s at t = 0.1 s):
# the path is only exactly swimmable without the forward-swimming constraint.
forward_only: false
output: {rate_hz: 100}
