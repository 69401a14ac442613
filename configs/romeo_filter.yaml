# Romeo, CMU 93_03 from the shared clips, the filtering approach with the real limits.
robot: romeo
motion:
  bvh: ../data/mocap/cmu_93_03.bvh
approach: filter
output: ../out/romeo_filter
