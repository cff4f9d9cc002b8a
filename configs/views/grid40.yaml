# The released code's 40 views: theta_y in {0,45,...,180} x theta_z in {0,45,...,315} (bish_spec.md 3.2).
kind: grid
