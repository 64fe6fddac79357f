"""`mems bench`: the loop's speed, each figure measured beside its baseline in the same run.

Modules: `problems` (the trajectories and loop objects benchmarked), `numerics` (Riccati,
controller tick, KF step, compiled kernels), `lockstep` (closed-loop steps per second in one
process), `realtime` (three node processes, and the soak), `targets` (each target, met or
not), `table` (the text output), `suite` (every section in one run) and `cli` (`mems bench`).
Nothing here asserts on time.
"""
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
