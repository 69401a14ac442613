# PR2 (robots/pr2.yaml, a robot spec), CMU 05_10 from the shared clips, the filtering
# approach with the real limits.
robot: ../robots/pr2.yaml
motion:
  bvh: ../data/mocap/cmu_05_10.bvh
approach: filter
output: ../out/pr2_filter
