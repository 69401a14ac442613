# Aldebaran Romeo (example-robot-data), pelvis fixed; 19 controlled joints.
name: romeo
files: example-robot-data
urdf: romeo_description/urdf/romeo.urdf
srdf: romeo_description/srdf/romeo.srdf
upper_body: [TrunkYaw,
             LShoulderPitch, LShoulderYaw, LElbowRoll, LElbowYaw, LWristRoll, LWristYaw,
             LWristPitch,
             RShoulderPitch, RShoulderYaw, RElbowRoll, RElbowYaw, RWristRoll, RWristYaw,
             RWristPitch,
             NeckYaw, NeckPitch, HeadPitch, HeadRoll]
torso_frame: torso
head_frame: HeadRoll
arms:
  left: {shoulder: LShoulderPitch, elbow: LElbowRoll, wrist: l_wrist, hand: l_gripper,
         elbow_joint: LElbowYaw}
  right: {shoulder: RShoulderPitch, elbow: RElbowRoll, wrist: r_wrist, hand: r_gripper,
          elbow_joint: RElbowYaw}
