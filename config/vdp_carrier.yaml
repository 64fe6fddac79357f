# The chapter's input: the applied voltage is V = u cos(nu tau) (6.81); B(tau) vanishes twice a
# carrier period, where (6.111) has no stabilizing solution (infeasible ticks are counted).
mems_run:
  ros__parameters:
    base: vdp_duffing.yaml
/**:
  ros__parameters:
    input_mode: carrier
