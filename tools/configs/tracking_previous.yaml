# the previous release's lidar-only lifecycle for the simulator's classes: 3 hits, every track reported
tracking:
  classes:
    person:
      min_hits_without_camera: null
      report_min_score_without_camera: null
    trolley:
      min_hits_without_camera: null
      report_min_score_without_camera: null
