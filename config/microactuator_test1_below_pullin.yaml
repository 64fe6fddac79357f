# Test 1: staircase below pull-in, 0.1 -> 0.2 -> 0.3.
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
      levels: [0.1, 0.2, 0.3]
