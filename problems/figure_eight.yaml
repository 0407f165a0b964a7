# A figure-eight: two circles of 0.3 m radius touching at the origin, swum at 2.2 cm/s: a
# counter-clockwise lap, then a clockwise one (171.4 s = 2 x 2 pi 0.3 / 0.022).  The lobes are
# a little tighter and faster than the circle of the paper's stroke (0.34 m at 2.06 cm/s), so
# the fish must bias its stroke one way and then the other: the paper's sinusoid (6) at 1 Hz
# with its offset and amplitude varying slowly (B-splines, 4 s breakpoints).  The path's
# curvature flips at the crossing, which no fish can do at once: the question is how closely
# it can swim the eight, and what the servo must do at the switch.  The fish is put at rest
# 0.1 m behind the crossing, facing +X; a run-up (runup_s: auto) brings it onto the first lobe.
# Grid: 20 intervals/s from the start.  At the default 10/s the re-simulation error is 4.0 mm
# (> tolerance/10) and the refinement to 20/s, warm-started, took 26 + 191 Ipopt iterations
# (7 min 27 s in all); started cold at 20/s: 139 iterations, 5 min 14 s, the same result.
name: figure_eight
horizon_s: 171.4
initial_state: {X: -0.1, Y: 0.0, psi_deg: 0}
path: {type: figure_eight, center: [0.0, 0.0], radius: 0.3, speed: 0.022}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: varying, amplitude_deg: varying, frequency_hz: 1.0,
        phase_deg: free, knot_spacing_s: 4}
method: {intervals_per_s: 20}
