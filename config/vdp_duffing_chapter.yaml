# The chapter's design on the coupled MEMS: the per-tick H-infinity controller (6.96)-(6.112)
# and the H-infinity Kalman filter (6.124)-(6.125), both on the nominal model (no estimated
# parameters), rho = 6. Everything else is vdp_duffing.yaml.
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
controller:
  ros__parameters:
    rho: 6.0
/**:
  ros__parameters:
    estimated: ''
