# Willow Garage PR2 (example-robot-data's pr2.urdf): two arms on a prismatic torso lift, a
# wheeled base (held fixed). The forearm and wrist rolls are continuous joints (2
# configuration variables), which this toolkit does not control: they stay locked at zero,
# leaving 5 joints per arm; 13 joints with the lift and the head.
name: pr2
files: example-robot-data
urdf: pr2_description/urdf/pr2.urdf
srdf: pr2_description/srdf/pr2.srdf
upper_body: [torso_lift_joint,
             l_shoulder_pan_joint, l_shoulder_lift_joint, l_upper_arm_roll_joint,
             l_elbow_flex_joint, l_wrist_flex_joint,
             r_shoulder_pan_joint, r_shoulder_lift_joint, r_upper_arm_roll_joint,
             r_elbow_flex_joint, r_wrist_flex_joint,
             head_pan_joint, head_tilt_joint]
torso_frame: torso_lift_link
head_frame: head_tilt_link
arms:
  left: {shoulder: l_shoulder_lift_link, elbow: l_elbow_flex_link, wrist: l_wrist_flex_link,
         hand: l_gripper_tool_frame, elbow_joint: l_elbow_flex_joint}
  right: {shoulder: r_shoulder_lift_link, elbow: r_elbow_flex_link, wrist: r_wrist_flex_link,
          hand: r_gripper_tool_frame, elbow_joint: r_elbow_flex_joint}
