# the previous release's boxes: person / trolley heights as the lidar saw them (not completed)
detection:
  complete_height: false
