# Electrostatic parallel-plate microactuator (chapter 6.2) under flatness-based adaptive
# neurofuzzy output feedback: staircase 0.2 -> 0.5 -> 0.7 (past pull-in at x = 1/3),
# deflection measured only. The controller never sees zeta or r_e. The reference and gain
# parameters must be equal in the estimator and controller sections (each node builds its own
# reference filter). dt = 1e-3: 90,000 ticks.
plant:
  ros__parameters:
    model: microactuator
    zeta: 1.0
    r_e: 1.0
    dt: 0.001
    substeps: 2
    measured: [x]
    initial_state: [0.0, 0.0, 0.0]
    sigma_w: 0.0
    sigma_v: 0.0001
    seed: 7
    mode: lockstep
    rate: 1000.0
    duration: 90.0
estimator:
  ros__parameters:
    model: microactuator
    method: flatness_observer
    measured: [x]
    zeta_hat: 1.0
    reference:
      levels: [0.2, 0.5, 0.7]
      step_time: 30.0
      bandwidth: 1.0
    K_poles: [-4.0, -4.0, -4.0]
    Ko_poles: [-10.0, -10.0, -10.0]
controller:
  ros__parameters:
    model: microactuator
    method: adaptive_fuzzy
    reference:
      levels: [0.2, 0.5, 0.7]
      step_time: 30.0
      bandwidth: 1.0
    K_poles: [-4.0, -4.0, -4.0]
    Ko_poles: [-10.0, -10.0, -10.0]
    r: 0.1
    rho: 1.0
    gamma_f: 2000.0
    gamma_g: 200.0
    theta_g0: 0.35
    g_min: 0.02
    u_max: 3.0
    contact_guard: 0.95
