"""Calibration files of real sensors, as their tools write them."""

# Kalibr's camchain.yaml for the EuRoC MAV sensor (its published cam0/cam1 calibration)
EUROC_CAMCHAIN = """\
cam0:
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  distortion_model: radtan
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
cam1:
  T_cn_cnm1:
  - [0.9999972564779, 0.0023129076, 0.0003760869, -0.1100738612]
  - [-0.0023168009, 0.9999325452, 0.0113820009, 0.0003991557]
  - [-0.0003497170, -0.0113828436, 0.9999351500, -0.0008537830]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.28368365, 0.07451284, -0.00010473, -3.555907e-05]
  distortion_model: radtan
  intrinsics: [457.587, 456.134, 379.999, 255.238]
  resolution: [752, 480]
  rostopic: /cam1/image_raw
"""
