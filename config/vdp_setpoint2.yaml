# Setpoint 2 (cf. Fig. 6.12, 6.17b): constant x1_d = 0.5.
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    reference:
      kind: constant
      offset: 0.5
