# Test 4: wide staircase 0.3 -> 0.6 -> 0.4 -> 0.8.
# Overlay on microactuator.yaml (with ros2 run: --params-file microactuator.yaml first).
mems_run:
  ros__parameters:
    base: microactuator.yaml
plant:
  ros__parameters:
    duration: 120.0
/**:
  ros__parameters:
    staircase:
      levels: [0.3, 0.6, 0.4, 0.8]
