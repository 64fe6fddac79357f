# Fast electrical dynamics, r_e = 0.1: the true input gain g = (4/(9 r_e)) q is about 10x the
# default initial g-hat, so the loop starts over-driven; initial g-hat 3.0 keeps g/g-hat near 1
# (mems_control.config.actuator_cases.RE_SMALL_CONFIG). Everything else is the default
# configuration.
mems_run:
  ros__parameters:
    base: microactuator.yaml
plant:
  ros__parameters:
    r_e: 0.1
controller:
  ros__parameters:
    theta_g0: 3.0
