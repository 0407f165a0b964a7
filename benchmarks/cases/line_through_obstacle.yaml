# A line through an obstacle's margin, 15 s, the paper's stroke (issue 37, issue 41): the
# desired path passes inside tank.obstacles[0]'s margin.
name: line_through_obstacle
horizon_s: 15
initial_state: {X: -0.1, Y: 0.5, psi_deg: 0}
tolerance_m: 0.01
path: {type: line, start: [0.0, 0.5], heading_deg: 0, speed: 0.02}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
tank:
  x: [-0.5, 1.5]
  y: [0.0, 1.0]
  obstacles: [{center: [0.2, 0.5], radius: 0.03}]
