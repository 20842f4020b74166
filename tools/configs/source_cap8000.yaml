# opt-in, see tools/configs/source_cap12000.yaml
slam:
  source_max_points: 8000
