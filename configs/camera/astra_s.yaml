# Orbbec Astra-S-like structured-light depth camera (the paper's eye-in-hand sensor), CameraCfg in
# bishtorch/sensor/camera.py. Provenance (none checked against a datasheet in this repository):
#  - 640 x 480 depth at 30 fps and a 0.4-2 m range: Orbbec's Astra S product sheet as remembered;
#  - fx = fy = 570.3 px: the OpenNI / ROS default for PrimeSense-class sensors, commonly used for Astra;
#    it gives a 58.6 x 45.6 deg field of view (the sheet quotes about 60 x 49.5 deg);
#  - baseline 0.075 m: assumed (Kinect-v1-class value of reference_notes F.2).
width: 640
height: 480
fx: 570.3
fy: 570.3
cx: 320.0
cy: 240.0
min_range: 0.4
max_range: 2.0
baseline: 0.075
