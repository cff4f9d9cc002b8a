# Named mode (issue 17), fixed on the selection protocol (fold seed 100, experiments/selection/selection.json):
# categorization by the paper's eq. 4 (the released score against every training image, not 2 prototypes per
# category) and a yaw search (each test cloud rendered turned by 0, 9, 18, 27 and 36 degrees about the vertical,
# the turn with the best prototype score kept: within 4.5 degrees of the bank's 45-degree azimuth step).
# Retrieval top-1 and the kNN smoothing as the paper; run it with mode=clean (the selection's pick):
#   bishtorch evaluate mode=clean bish=every_image_yaw_search      (reported: experiment=every_image_yaw_search)
defaults:
  - default
  - _self_
categorize: eq4
yaw_search_deg: [0.0, 9.0, 18.0, 27.0, 36.0]
yaw_search_score: prototypes
