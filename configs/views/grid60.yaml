# 60 views: the released grid's rule at 36 degrees: theta_y in {0,36,...,180} x theta_z in {0,36,...,324}
# (Table II, Pi5; see grid24.yaml).
kind: grid
grid_theta_y_deg: [0, 36, 72, 108, 144, 180]
grid_theta_z_deg: [0, 36, 72, 108, 144, 180, 216, 252, 288, 324]
