# Setpoint 3 (cf. Fig. 6.13, 6.18a): smoothed staircase 0 -> 0.6 -> -0.6 -> 0.
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    reference:
      kind: smooth_steps
      offset: 0.0
      levels: [0.6, -0.6, 0.0]
      step_times: [5.0, 17.0, 29.0]
      transition: 3.0
