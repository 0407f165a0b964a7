# A fish put 6 cm beside the start of the paper's circle (outside it) and turned 25 deg, free
# tail, 20 s, run-up auto (issue 37).
name: turned
horizon_s: 20
initial_state: {X: 0.0, Y: -0.4013, psi_deg: 25}
tolerance_m: 0.01
path: {type: circle, center: [0.0, 0.0], radius: 0.3413, speed: 0.0206, direction: ccw,
       start_angle_deg: -90}
tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: free}}
