# Autodesk 3ds Max Biped ("Bip01 L UpperArm"; any "Bip..." name, spaces or underscores); cm, z up.
name: biped
units: cm
up: z
prefixes: ["Bip*[ _]"]
joints:
  hips: Pelvis
  left_hip: "L[ _]Thigh"
  right_hip: "R[ _]Thigh"
  chest: [Spine3, Spine2, Spine1, Spine]
  head: Head
  left_shoulder: "L[ _]UpperArm"
  left_elbow: "L[ _]Forearm"
  left_wrist: "L[ _]Hand"
  left_hand: ["L[ _]Finger2", "L[ _]Finger1", "L[ _]Hand_end"]
  right_shoulder: "R[ _]UpperArm"
  right_elbow: "R[ _]Forearm"
  right_wrist: "R[ _]Hand"
  right_hand: ["R[ _]Finger2", "R[ _]Finger1", "R[ _]Hand_end"]
