# Test 2: staircase past pull-in (x = 1/3), 0.2 -> 0.5 -> 0.7 (the default).
# Overlay on microactuator.yaml (with ros2 run: --params-file microactuator.yaml first).
mems_run:
  ros__parameters:
    base: microactuator.yaml
plant:
  ros__parameters:
    duration: 90.0
/**:
  ros__parameters:
    staircase:
      levels: [0.2, 0.5, 0.7]
