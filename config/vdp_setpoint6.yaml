# Setpoint 6 (cf. Fig. 6.16, 6.19b): offset slow cosine, x1_d = 0.4 + 0.4 cos(0.3 tau).
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    reference:
      kind: sines
      offset: 0.4
      amplitudes: [0.4]
      frequencies: [0.3]
      phases: [1.5707963267948966]
