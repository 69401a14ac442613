# PAL Robotics TIAGo++ (example-robot-data's tiago_dual.urdf): two 7-dof arms on a prismatic
# torso lift, a wheeled base (held fixed), no legs. A robot spec of the kind `robot:` takes
# (see the README, "Your robot"); 17 joints, the hands' fingers locked open.
name: tiago_dual
files: example-robot-data
urdf: tiago_description/robots/tiago_dual.urdf
upper_body: [torso_lift_joint,
             arm_left_1_joint, arm_left_2_joint, arm_left_3_joint, arm_left_4_joint,
             arm_left_5_joint, arm_left_6_joint, arm_left_7_joint,
             arm_right_1_joint, arm_right_2_joint, arm_right_3_joint, arm_right_4_joint,
             arm_right_5_joint, arm_right_6_joint, arm_right_7_joint,
             head_1_joint, head_2_joint]
torso_frame: torso_lift_link
head_frame: head_2_link
arms:
  left: {shoulder: arm_left_2_link, elbow: arm_left_4_link, wrist: arm_left_6_link,
         hand: arm_left_tool_link, elbow_joint: arm_left_4_joint}
  right: {shoulder: arm_right_2_link, elbow: arm_right_4_link, wrist: arm_right_6_link,
          hand: arm_right_tool_link, elbow_joint: arm_right_4_joint}
