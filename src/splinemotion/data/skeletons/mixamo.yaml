# Adobe Mixamo, with or without the "mixamorig:" namespace (also "mixamorig1:", ...); cm, y up.
name: mixamo
units: cm
up: y
prefixes: ["", "mixamorig*:"]
joints:
  hips: Hips
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  chest: [Spine2, Spine1]
  head: Head
  left_shoulder: LeftArm
  left_elbow: LeftForeArm
  left_wrist: LeftHand
  left_hand: [LeftHandMiddle1, LeftHandIndex1, LeftHand_end]
  right_shoulder: RightArm
  right_elbow: RightForeArm
  right_wrist: RightHand
  right_hand: [RightHandMiddle1, RightHandIndex1, RightHand_end]
