# GPD's default hand (atenpas/gpd cfg/hand_geometry.cfg; reference_notes B.2), HandCfg in bishtorch/grasp/hand.py.
# The palm box is not in GPD (its palm test is "no point behind the finger base"): a thin plate as wide as the hand.
finger_width: 0.01
hand_outer_diameter: 0.12
hand_depth: 0.06
hand_height: 0.02
init_bite: 0.01
palm_depth: 0.02
palm_width: 0.12
palm_height: 0.02
