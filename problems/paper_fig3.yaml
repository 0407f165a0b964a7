# The paper's Fig. 3 experiment, simulated with the CFD drag coefficient C_D = 2.44 (Table I):
# tail law (6) with theta0 = -9.5 deg, A = 15.5 deg, f = 1 Hz, from rest.
name: paper_fig3
horizon_s: 60
initial_state: rest
fish: {C_D: 2.44}
tail:
  stall_deg: 30
  law: {type: sinusoid, offset_deg: -9.5, amplitude_deg: 15.5, frequency_hz: 1.0, phase_deg: 0}
output: {rate_hz: 100}
