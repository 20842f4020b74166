# small_gicp's registration on 2 OpenMP threads (slam.registration_threads)
slam:
  registration_threads: 2
