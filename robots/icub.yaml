# iCub (IIT), example-robot-data's icub.urdf: a 1 m humanoid, its base frame faces -x.
# A robot spec of the kind `robot:` takes (see the README, "Your robot"); 20 joints.
name: icub
files: example-robot-data
urdf: icub_description/robots/icub.urdf
srdf: icub_description/srdf/icub.srdf
base_axes: {forward: -x, up: z}
upper_body: [torso_pitch, torso_roll, torso_yaw,
             l_shoulder_pitch, l_shoulder_roll, l_shoulder_yaw, l_elbow, l_wrist_prosup,
             l_wrist_pitch, l_wrist_yaw,
             r_shoulder_pitch, r_shoulder_roll, r_shoulder_yaw, r_elbow, r_wrist_prosup,
             r_wrist_pitch, r_wrist_yaw,
             neck_pitch, neck_roll, neck_yaw]
torso_frame: chest
head_frame: head
arms:
  left: {shoulder: l_shoulder_pitch, elbow: l_elbow, wrist: l_wrist_pitch, hand: l_gripper,
         elbow_joint: l_elbow}
  right: {shoulder: r_shoulder_pitch, elbow: r_elbow, wrist: r_wrist_pitch, hand: r_gripper,
          elbow_joint: r_elbow}
