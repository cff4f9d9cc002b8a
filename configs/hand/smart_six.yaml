# The robot's own parallel gripper (GripperCfg in bishtorch/robot/urdf.py) as a HandCfg; equals
# HandCfg.from_gripper(GripperCfg()): finger 0.02 x 0.012 x 0.06 (height, width, depth), stroke 0.08, closed gap 0,
# housing 0.06 x 0.12 x 0.08 (height, width, depth) as the palm box.
finger_width: 0.012
hand_outer_diameter: 0.104
hand_depth: 0.06
hand_height: 0.02
init_bite: 0.01
palm_depth: 0.08
palm_width: 0.12
palm_height: 0.06
