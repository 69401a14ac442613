# Problem instance: g1, 2 s of CMU 05_10 from 2.0 s, torque limits x 0.5.
robot: g1
motion:
  bvh: ../data/mocap/cmu_05_10.bvh
  start: 2.0
  duration: 2.0
retarget:
  mode: raw  # the instance as defined (the paper's Theta(n)); with the feasible reference the
             # stream's joint limiter overshoots torque 1.025 x between its check points
limits:
  torque_scale: 0.5
approach: optimization
plots: false
output: ../out/problems/g1_05_10
