# Problem instance: Centauro (robots/centauro.yaml, a robot spec: two 6-dof arms and a torso
# yaw on a wheeled quadruped base), 2 s of CMU 05_02 from 3.0 s, torque limits x 1.0.
robot: ../robots/centauro.yaml
motion:
  bvh: ../data/mocap/cmu_05_02.bvh
  start: 3.0
  duration: 2.0
limits:
  torque_scale: 1.0
approach: optimization
plots: false
output: ../out/problems/centauro_05_02
