# r_e = 0.1 under the chapter's form (microactuator_chapter.yaml): there the true input gain
# g = (4/(9 r_e)) q is about 10x its initial g-hat 0.35, so the loop starts over-driven;
# initial g-hat 3.0 keeps g/g-hat near 1 (mems_control.config.actuator_cases.RE_SMALL_CONFIG).
# The default configuration (microactuator.yaml) needs no overlay for r_e = 0.1.
mems_run:
  ros__parameters:
    base: microactuator_chapter.yaml
plant:
  ros__parameters:
    r_e: 0.1
controller:
  ros__parameters:
    theta_g0: 3.0
