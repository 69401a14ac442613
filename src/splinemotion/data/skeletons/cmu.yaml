# CMU Graphics Lab Motion Capture Database, BVH conversion (also Motionbuilder-style names).
# Lengths: the ASF's "length 0.45" (1 unit = 1/0.45 inch); y up.
name: cmu
units: 0.056444
up: y
joints:
  hips: Hips
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  chest: [Spine1, Spine]      # the top of the spine, below the neck
  head: Head
  left_shoulder: LeftArm      # the upper arm's root (LeftShoulder is the clavicle)
  left_elbow: LeftForeArm
  left_wrist: LeftHand
  left_hand: [LeftHandIndex1, LeftFingerBase, LeftHand_end]   # a point beyond the wrist
  right_shoulder: RightArm
  right_elbow: RightForeArm
  right_wrist: RightHand
  right_hand: [RightHandIndex1, RightFingerBase, RightHand_end]
