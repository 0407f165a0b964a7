"""The closed loop's defaults, each written once: the re-plan's lead, breakpoints and shooting
step [s], the estimator's noises and priors, the tracking cost's weights and the Gauss-Newton's
steps.  The camera's and the re-plan's rate and horizon are :mod:`fishocp.model.parts`'."""
from __future__ import annotations

import numpy as np

#: how far ahead the new frames start [s] (the compute budget and the radio), the correction's breakpoints
#: [s] and the shooting step [s]
LEAD_S = 0.2
KNOT_S = 0.2
STEP_S = 0.1
#: finer correction breakpoints [s] are refused: 0.1 s was seen to diverge on the paper's
#: case (160-290 mm, where 0.2 s keeps it within 8 mm)
MIN_KNOT_S = 0.2
#: the estimator's process noise on the six states, as a random walk's intensity [per √s of
#: X, Y [m], ψ [rad], v_cx, v_cy [m/s], ω_z [rad/s]]
PROCESS_NOISE = np.array([1e-4, 1e-4, 1e-3, 5e-3, 5e-3, 5e-2])
#: the model's error the estimator learns besides the parameters (offset-free tracking): three
#: accelerations (surge, sway [m/s²], yaw [rad/s²]), each a random walk of this intensity
#: [per √s], from a prior of this size (a drag coefficient 20 % off is ~3e-3 m/s² at 2 cm/s)
ND = 3
DISTURBANCE_NOISE = np.array([1e-3, 1e-3, 1e-2])
DISTURBANCE_PRIOR = np.array([3e-3, 3e-3, 3e-2])
#: the parameters the estimator adapts (online identification): their relative errors are
#: random walks of this intensity [per √s] from a prior of this size, kept in this range
ADAPT = ("C_D", "C_L", "K_D")
PARAMETER_PRIOR = 0.2
PARAMETER_NOISE = 0.01
PARAMETER_RANGE = (-0.6, 1.5)
#: the reference's sampling [s]
REFERENCE_STEP_S = 0.01
#: the heading's lever in the tracking cost [m] (an error of 1 rad counts as this distance);
#: the terminal velocities' weight [s] (a velocity error counts as the distance it makes in
#: this time)
HEADING_ARM_M = 0.05
TERMINAL_S = 1.0
#: the weight of the correction's size (its bias in half stall ranges, its gain as it is)
#: beside the tracking term (in tolerance² units): it keeps a correction that buys nothing at
#: 0, and one that would chase the camera's noise small.  Measured on the circle plan (C_D 2.074
#: true fish): 1e-3 let it chase the noise (13.7 mm with a 15 Hz camera, 9.97 mm on one of six
#: 30 Hz seeds); 0.3 kept 5.2 mm over those six seeds (worst 5.7) and at most 6.5 mm over eight
#: cameras (15 / 30 / 60 Hz, 0.05-0.2 s, 1-2 mm); 0.03-1 all did better than 1e-3, 1 was
#: slower to correct (6.1 mm worst)
CORRECTION_WEIGHT = 0.3
#: the correction's gain stays within ±this (the stroke between 0 and twice the plan's)
GAIN_RANGE = 1.0
#: the re-plan's Gauss-Newton: at most this many steps (warm-started from the running
#: correction, three steps track as well as eight: 5.46 mm against 5.68 mm on the paper's
#: case), stopped earlier when a step changes the squared residual by less than this fraction
GN_MAX_STEPS = 3
GN_RTOL = 1e-4
#: a re-plan's tail may move this many times faster than the plan's (its largest |θ̈| and
#: jerk): what bounds how far the servo's spline rises between the points where the limits
#: are imposed (Controller._limits)
PEAK_FACTOR = 3.0
#: a re-plan's constraints count as kept to this (rad, rad/s, rad/s², m: the QP's accuracy
#: and far below what a servo resolves); else its frames are not sent
GN_FEASIBILITY = 1e-8
#: the re-plan's soft rows (GaussNewton: the walls' and the obstacles' margins): a breach of
#: SOFT_UNIT of the tolerance (0.1 mm at 10 mm) costs SOFT_PENALTY in the tracking cost's
#: units, so 1 mm past the margin line costs five times as much as tracking the plan 1 mm off
#: over the whole horizon.  Not an exact penalty: the camera's noise puts the estimate a
#: millimetre or two past a line the plan rides, and a price that forbids any breach made the
#: re-plan give up tracking to buy back fractions of a millimetre.  On results/tank_wall, the
#: C_D 2.074 fish, camera seeds 0-19 (the fish's largest deviation; how far past the margin
#: line it went): 0.005 gave 18 of 20 within the tolerance, at most 3.1 mm past; 0.02, 17 and
#: 5.5 mm; 0.1, 17 and 97 mm; 1.0, 18 and 93 mm (the two it lost, lost far)
SOFT_PENALTY = 0.005
SOFT_UNIT = 0.01
