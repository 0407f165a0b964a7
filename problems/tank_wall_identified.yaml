# problems/tank_wall.yaml planned again with the fish identified from its tracked run
# (README "The experiment loop"): the fish: block below is results/tank_wall_run-identify/
# identified.yaml, pasted.
name: tank_wall_identified
horizon_s: 20
initial_state: {X: 0.4, Y: 0.125, psi_deg: 0}
tolerance_m: 0.01
tank: {x: [0.0, 5.0], y: [0.0, 1.0]}
path: {type: line, start: [0.5, 0.125], heading_deg: 0, speed: 0.02}
tail:
  stall_deg: 30
  max_rate_deg_s: 200
  law: {type: sinusoid, offset_deg: free, amplitude_deg: free, frequency_hz: 1.0, phase_deg: free}
fish:
  m_b: 0.3
  m_star: 4.42
  l1: 0.07
  l2: 0.05
  J: 0.0005
  S_A: 0.011
  C_D: 2.0745674342079066
  C_L: 3.41
  K_D: 0.00065
  rho: 1000.0
  added_mass_ratio: 0.1
