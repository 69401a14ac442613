# Poser / DAZ Studio ("lShldr", "rForeArm"); inches, y up.
name: poser
units: inch
up: y
joints:
  hips: hip
  left_hip: lThigh
  right_hip: rThigh
  chest: chest
  head: head
  left_shoulder: lShldr
  left_elbow: lForeArm
  left_wrist: lHand
  left_hand: [lMid1, lIndex1, lHand_end]
  right_shoulder: rShldr
  right_elbow: rForeArm
  right_wrist: rHand
  right_hand: [rMid1, rIndex1, rHand_end]
