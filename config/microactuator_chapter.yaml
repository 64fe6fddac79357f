# The chapter's form of the adaptive neurofuzzy output feedback (6.32)-(6.67), for comparison
# with the default (microactuator.yaml): the laws driven by the observation error alone
# (no tracking term gamma_t, no normalization), no static feed-forward, g-hat adapted from
# 0.35, K and K_o poles at -4 and -10, reference bandwidth 1 (the previous defaults; signs
# corrected as in docs/deviations.md: add `--set controller.literal_signs=true` for the
# chapter's printed signs).
mems_run:
  ros__parameters:
    base: microactuator.yaml
controller:
  ros__parameters:
    theta_g0: 0.35
    gamma_f: 2000.0
    gamma_g: 200.0
    gamma_t: 0.0
    sigma_f: 0.0
    normalized_laws: false
    static_feedforward: false
/**:
  ros__parameters:
    staircase:
      bandwidth: 1.0
    K_poles: [-4.0, -4.0, -4.0]
    Ko_poles: [-10.0, -10.0, -10.0]
