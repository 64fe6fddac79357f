# Test 3: descending staircase 0.7 -> 0.5 -> 0.2.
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
      levels: [0.7, 0.5, 0.2]
