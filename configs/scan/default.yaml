# Predefined eye-in-hand scan path (ScanPathCfg in bishtorch/scene/scan_path.py): two arcs of look-at poses
# 0.7 m from the table centre, on the robot's side of the table, solved by IK for camera_optical.
target: [0.95, 0.0, 0.05]     # robot frame [m]: table centre (SceneCfg.table_center) + 5 cm
radius: 0.7                   # within the sensor range 0.5-2 m of Table I
elevations_deg: [65.0, 40.0]
azimuth_deg: [120.0, 240.0]   # 180 = the side facing the robot base
poses_per_arc: 8
frame: camera_optical
q_home: [0.0, 0.3, -1.9, 0.0, -1.0, 0.0]
ik_starts: 15
ik_iters: 150
seed: 0
