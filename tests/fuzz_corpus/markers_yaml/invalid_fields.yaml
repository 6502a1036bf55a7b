tags:
  - id: -1
    size: 0
    frame: side
    pose: [nan, 0, 0]
