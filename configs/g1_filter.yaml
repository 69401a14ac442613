# Unitree G1, the first 3 s of the bundled clip, the paper's filters without self-collision.
robot: g1
motion:
  bvh: bundled
  duration: 3.0
collision: none
approach: filter
filter:
  mode: paper           # Section 3's filters (the default "sweep" holds every limit)
  velocity_check: mid   # the paper's knot + mid-period checks only
output: ../out/g1_filter
