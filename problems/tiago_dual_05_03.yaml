# Problem instance: TIAGo++ (robots/tiago_dual.yaml, a robot spec: two arms on a prismatic
# torso lift, no legs), 2 s of CMU 05_03 from 1.0 s, torque limits x 1.0.
robot: ../robots/tiago_dual.yaml
motion:
  bvh: ../data/mocap/cmu_05_03.bvh
  start: 1.0
  duration: 2.0
limits:
  torque_scale: 1.0
approach: optimization
plots: false
output: ../out/problems/tiago_dual_05_03
