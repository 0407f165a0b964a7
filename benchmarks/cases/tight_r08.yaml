# A tight, fast circle from rest: the fish at rest at the circle's start, facing along it,
# free tail within 30 deg and 200 deg/s, run-up auto; an independent search swam it within
# the 10 mm tolerance (issue 37).
name: tight_r08
horizon_s: 10
initial_state: rest
tolerance_m: 0.01
path: {type: circle, center: [0.0, 0.08], radius: 0.08, speed: 0.04, direction: ccw, start_angle_deg: -90}
tail: {stall_deg: 30, max_rate_deg_s: 200, law: {type: free}}
