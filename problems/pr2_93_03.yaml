# Problem instance: PR2 (robots/pr2.yaml, a robot spec: 5-dof arms on a prismatic torso lift,
# the continuous rolls locked), 2 s of CMU 93_03 from 0.5 s, torque limits x 1.0.
robot: ../robots/pr2.yaml
motion:
  bvh: ../data/mocap/cmu_93_03.bvh
  start: 0.5
  duration: 2.0
limits:
  torque_scale: 1.0
approach: optimization
plots: false
output: ../out/problems/pr2_93_03
