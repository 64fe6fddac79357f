# Setpoint 4 (cf. Fig. 6.14, 6.18b): sum of sines 0.5 sin(0.4 tau) + 0.3 sin(1.1 tau).
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    reference:
      kind: sines
      offset: 0.0
      amplitudes: [0.5, 0.3]
      frequencies: [0.4, 1.1]
      phases: [0.0, 0.0]
