# tank_wall.yaml planned with room for the closed loop's feedback: the same swim along the
# paper's tank wall, the plan held inside by control.margin auto (the walls' margin 3 mm wider,
# 3 x the camera's 1 mm noise; the stall bounds 1.5 deg narrower; the rate limit 10 deg/s
# lower), so that the closed loop's re-plans have room to correct; the closed loop corrects
# within the problem's own limits.
# Expected: feasible with the closed loop's margin; closed loop on the C_D 2.074 fish with the
# paper's camera within the tolerance where the plain plan, riding its rate limit, is not.
name: tank_wall_margin
horizon_s: 20
initial_state: {X: 0.4, Y: 0.125, psi_deg: 0}
tolerance_m: 0.01
tank: {x: [0.0, 5.0], y: [0.0, 1.0]}
path: {type: line, start: [0.5, 0.125], heading_deg: 0, speed: 0.02}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
control: {margin: auto}
