# Unitree G1, the first 3 s of the bundled clip, filtering without self-collision.
robot: g1
motion:
  bvh: bundled
  duration: 3.0
collision: none
approach: filter
filter:
  velocity_check: mid   # the paper's knot + mid-period checks only
output: ../out/g1_filter
