# 24 views: the released grid's rule (one angular step for elevation and azimuth, poles included) at 60 degrees:
# theta_y in {0,60,120,180} x theta_z in {0,60,...,300} (Table II, Pi4). At 45 degrees the rule gives the
# released 40 views, at 36 degrees the 60 of Pi5: the paper's three view counts.
kind: grid
grid_theta_y_deg: [0, 60, 120, 180]
grid_theta_z_deg: [0, 60, 120, 180, 240, 300]
