# A new user's circle: 0.25 m radius, clockwise, at 3 cm/s, with the paper's 1 Hz stroke (6),
# its offset and amplitude chosen by the solver.  Too fast for this stroke to turn so tightly:
# the verdict is infeasible, and it says what to change: the fastest path.speed at which the
# circle is certified (a bisection on certified checks, to 5 %).
# Where to put the fish: at rest 0.1 m behind the circle's start (0, -0.25) m, facing along it
# (clockwise there is -X): X = 0.1 m, Y = -0.25 m, heading 180 deg.
name: fast_circle
horizon_s: 10
initial_state: {X: 0.1, Y: -0.25, psi_deg: 180}
path: {type: circle, center: [0.0, 0.0], radius: 0.25, speed: 0.03, direction: cw}
tail:
  stall_deg: 30
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0}
