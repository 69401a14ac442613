# Problem instance: talos, 2 s of CMU 93_03 from 1.0 s, torque limits x 1.0.
robot: talos
motion:
  bvh: ../data/mocap/cmu_93_03.bvh
  start: 1.0
  duration: 2.0
limits:
  torque_scale: 1.0
approach: optimization
plots: false
output: ../out/problems/talos_93_03
