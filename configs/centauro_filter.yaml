# Centauro (robots/centauro.yaml, a robot spec), CMU 05_02 from the shared clips, the
# filtering approach with the real limits.
robot: ../robots/centauro.yaml
motion:
  bvh: ../data/mocap/cmu_05_02.bvh
approach: filter
output: ../out/centauro_filter
