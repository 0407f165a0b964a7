# identified by fishocp identify from problems/tracks/tank_wall_run.csv (identified)
# C_D = 2.07465 (95 %: 2.07262 ... 2.07669)
fish:
  m_b: 0.3
  m_star: 4.42
  l1: 0.07
  l2: 0.05
  J: 0.0005
  S_A: 0.011
  C_D: 2.0746531658869904
  C_L: 3.41
  K_D: 0.00065
  rho: 1000.0
  added_mass_ratio: 0.1
