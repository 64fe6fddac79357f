# Setpoint 5 (cf. Fig. 6.15, 6.19a): faster and larger sine, x1_d = 1.0 sin(0.8 tau).
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    reference:
      kind: sines
      offset: 0.0
      amplitudes: [1.0]
      frequencies: [0.8]
      phases: [0.0]
