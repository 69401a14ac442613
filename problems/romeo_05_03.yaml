# Problem instance: romeo, 2 s of CMU 05_03 from 0.5 s, torque limits x 0.5.
robot: romeo
motion:
  bvh: ../data/mocap/cmu_05_03.bvh
  start: 0.5
  duration: 2.0
limits:
  torque_scale: 0.5
approach: optimization
plots: false
output: ../out/problems/romeo_05_03
