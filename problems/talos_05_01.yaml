# Problem instance: talos, 2 s of CMU 05_01 from 0.0 s, torque limits x 0.5.
robot: talos
motion:
  bvh: ../data/mocap/cmu_05_01.bvh
  start: 0.0
  duration: 2.0
limits:
  torque_scale: 0.5
approach: optimization
plots: false
output: ../out/problems/talos_05_01
