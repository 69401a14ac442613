# TIAGo++ (robots/tiago_dual.yaml, a robot spec), CMU 05_01 from the shared clips, the
# filtering approach with the real limits.
robot: ../robots/tiago_dual.yaml
motion:
  bvh: ../data/mocap/cmu_05_01.bvh
approach: filter
output: ../out/tiago_dual_filter
