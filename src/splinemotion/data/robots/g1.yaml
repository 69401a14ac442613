# Unitree G1, 29 dof (example-robot-data), pelvis fixed; 17 controlled joints (the head is
# rigidly fixed to the torso).
name: g1
files: example-robot-data
urdf: g1_description/urdf/g1_29dof_rev_1_0.urdf
upper_body: [waist_yaw_joint, waist_roll_joint, waist_pitch_joint,
             left_shoulder_pitch_joint, left_shoulder_roll_joint, left_shoulder_yaw_joint,
             left_elbow_joint, left_wrist_roll_joint, left_wrist_pitch_joint,
             left_wrist_yaw_joint,
             right_shoulder_pitch_joint, right_shoulder_roll_joint, right_shoulder_yaw_joint,
             right_elbow_joint, right_wrist_roll_joint, right_wrist_pitch_joint,
             right_wrist_yaw_joint]
torso_frame: torso_link
head_frame: null
arms:
  left: {shoulder: left_shoulder_roll_joint, elbow: left_elbow_joint,
         wrist: left_wrist_pitch_joint, hand: left_rubber_hand, elbow_joint: left_elbow_joint}
  right: {shoulder: right_shoulder_roll_joint, elbow: right_elbow_joint,
          wrist: right_wrist_pitch_joint, hand: right_rubber_hand,
          elbow_joint: right_elbow_joint}
