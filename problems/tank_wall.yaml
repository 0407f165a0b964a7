# A straight swim along the long wall of the paper's tank (5 m x 1 m, section IV): the desired
# line runs 0.13 m from the wall y = 0, and the fish's centre of mass must keep the default
# margin (l1 + l2 = 0.12 m, the tail's reach) from every wall.  The fish is put at rest 0.1 m
# behind the line's start, (0.4, 0.125) m, facing +X; a run-up (runup_s: auto) brings it on.
# Expected: the closest path stays inside the tank, and tank.y (min wall) is named active when
# the stroke's sideways wiggle would take the fish closer.
name: tank_wall
horizon_s: 20
initial_state: {X: 0.4, Y: 0.125, psi_deg: 0}
tolerance_m: 0.01
tank: {x: [0.0, 5.0], y: [0.0, 1.0]}
path: {type: line, start: [0.5, 0.125], heading_deg: 0, speed: 0.02}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
