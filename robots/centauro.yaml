# IIT Centauro (example-robot-data's centauro.urdf): a humanoid upper body on four wheeled
# legs (held fixed at the SRDF's homing posture); two 6-dof arms and a torso yaw, 13 joints.
# A robot spec of the kind `robot:` takes (see the README, "Your robot").
name: centauro
files: example-robot-data
urdf: centauro_description/urdf/centauro.urdf
srdf: centauro_description/srdf/centauro.srdf
reference_posture: homing_nominal
upper_body: [torso_yaw,
             j_arm1_1, j_arm1_2, j_arm1_3, j_arm1_4, j_arm1_5, j_arm1_6,
             j_arm2_1, j_arm2_2, j_arm2_3, j_arm2_4, j_arm2_5, j_arm2_6]
torso_frame: torso_2
head_frame: null
arms:
  left: {shoulder: j_arm1_2, elbow: j_arm1_4, wrist: j_arm1_6, hand: ball1_tip,
         elbow_joint: j_arm1_4}
  right: {shoulder: j_arm2_2, elbow: j_arm2_4, wrist: j_arm2_6, hand: ball2_tip,
          elbow_joint: j_arm2_4}
