# Ubisoft La Forge LAFAN1 (no finger joints: the hand is the wrist's end site); cm, y up.
name: lafan1
units: cm
up: y
joints:
  hips: Hips
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  chest: [Spine2, Spine1]
  head: Head
  left_shoulder: LeftArm
  left_elbow: LeftForeArm
  left_wrist: LeftHand
  left_hand: LeftHand_end
  right_shoulder: RightArm
  right_elbow: RightForeArm
  right_wrist: RightHand
  right_hand: RightHand_end
