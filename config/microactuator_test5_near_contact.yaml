# Test 5: close to contact, 0.5 -> 0.7 -> 0.9.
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
      levels: [0.5, 0.7, 0.9]
