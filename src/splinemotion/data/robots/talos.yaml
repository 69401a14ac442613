# PAL Robotics Talos (example-robot-data), pelvis fixed; 18 controlled joints.
name: talos
files: example-robot-data      # urdf / srdf below are relative to its robots folder
urdf: talos_data/robots/talos_reduced.urdf
srdf: talos_data/srdf/talos.srdf
upper_body: [torso_1_joint, torso_2_joint,
             arm_left_1_joint, arm_left_2_joint, arm_left_3_joint, arm_left_4_joint,
             arm_left_5_joint, arm_left_6_joint, arm_left_7_joint,
             arm_right_1_joint, arm_right_2_joint, arm_right_3_joint, arm_right_4_joint,
             arm_right_5_joint, arm_right_6_joint, arm_right_7_joint,
             head_1_joint, head_2_joint]
torso_frame: torso_2_link
head_frame: head_2_link
arms:
  left: {shoulder: arm_left_2_link, elbow: arm_left_4_link, wrist: arm_left_7_link,
         hand: gripper_left_base_link, elbow_joint: arm_left_4_joint}
  right: {shoulder: arm_right_2_link, elbow: arm_right_4_link, wrist: arm_right_7_link,
          hand: gripper_right_base_link, elbow_joint: arm_right_4_joint}
# at both ends of the URDF's arm_*_1_joint range the shoulder's mesh (arm_*_2_link) reaches
# 0.4-1.2 mm into torso_2_link's, whatever arm_*_2_joint: stop 2 mm short
limits:
  arm_left_1_joint: {lower: -1.53, upper: 0.49}
  arm_right_1_joint: {lower: -0.49, upper: 1.53}
