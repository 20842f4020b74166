# the detector's deskew and clustering in the main process (as before detection.process)
detection:
  process: false
