# Electrostatic parallel-plate microactuator (chapter 6.2) under flatness-based adaptive
# neurofuzzy output feedback: staircase 0.2 -> 0.5 -> 0.7 (past pull-in at x = 1/3),
# deflection measured only. The sampling (dt = 1e-3, 2 RK4 sub-steps: 90,000 ticks), the
# gains and the controller's tunables are the declared defaults (`mems_control.config`); this
# file states what the scenario chooses. The staircase is shared by the estimator and the
# controller (each builds its own reference filter): `/**` (last, see vdp_duffing.yaml) gives
# it to every node, the plant ignores it. zeta and r_e are the plant's alone: the controller
# never sees them.
plant:
  ros__parameters:
    zeta: 1.0
    r_e: 1.0
    sigma_v: 0.0001
    seed: 7
    duration: 90.0
estimator:
  ros__parameters:
    method: flatness_observer
controller:
  ros__parameters:
    method: adaptive_fuzzy
/**:
  ros__parameters:
    model: microactuator
    staircase:
      levels: [0.2, 0.5, 0.7]
      step_time: 30.0
