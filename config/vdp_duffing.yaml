# Coupled Van der Pol-Duffing MEMS (chapter 6.3) under nonlinear H-infinity control with the
# H-infinity Kalman filter. Voltage input mode, x1_d = 0.8 sin(0.5 tau), 40 time units.
# Joint state-parameter estimation: the filter estimates gamma1, Omega^2, k, gamma2, delta with
# the state and the controller uses the estimated model (docs/robustness.md);
# vdp_duffing_chapter.yaml is the chapter's design with the nominal model.
# ros2 run mems_control mems_plant --ros-args --params-file vdp_duffing.yaml  (and likewise
# mems_estimator, mems_controller); `mems run vdp_duffing` runs all three in one process.
# The model and its parameters are shared by the three nodes: `/**` (last, so that a
# `-p name:=value` on the command line, which rcl files under `/**`, still overrides this
# file) gives them to every node in any namespace (-r __ns:=/dev1); they are not repeated in
# a node's section, which could not override them.
plant:
  ros__parameters:
    dt: 0.01
    substeps: 10
    measured: [x1, x3]
    initial_state: [1.0, 0.0, 0.5, 0.0]
    sigma_w: 0.01
    seed: 1
    mode: lockstep
    rate: 100.0
    duration: 40.0
estimator:
  ros__parameters:
    method: hinf_kf
    dt: 0.01
    substeps: 10
    measured: [x1, x3]
    initial_estimate: [0.0, 0.0, 0.0, 0.0]
    P0: [1.0, 1.0, 1.0, 1.0]
    Q: [1.0e-6, 1.0e-6, 1.0e-6, 1.0e-6]
    R: [1.0e-4, 1.0e-4]
    W: [1.0, 1.0, 1.0, 1.0]
    theta: 0.01
controller:
  ros__parameters:
    method: hinf
    Q: [1.0, 1.0, 1.0, 1.0]
    r: 0.01
    rho: 10.0
    feedforward: true
    u_max: 50.0
    reference:
      kind: sines
      offset: 0.0
      amplitudes: [0.8]
      frequencies: [0.5]
      phases: [0.0]
/**:
  ros__parameters:
    model: vdp_duffing
    input_mode: voltage
    gamma1: 0.5
    gamma2: 0.3
    Omega: 1.1
    k: 0.8
    delta: 0.8
    nu: 1.0
    # the sensor noise of the plant, and the estimator's R = sigma_v^2 I
    sigma_v: 0.01
    # what the estimator estimates beyond x and the controller takes into its model
    estimated: gamma1, Omega2, k, gamma2, delta
