# Setpoint 1 (cf. Fig. 6.11, 6.17a): x1_d = 0.8 sin(0.5 tau), the base scenario.
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    reference:
      kind: sines
      offset: 0.0
      amplitudes: [0.8]
      frequencies: [0.5]
      phases: [0.0]
