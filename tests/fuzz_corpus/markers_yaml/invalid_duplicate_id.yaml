family: tag36h11
tags:
  - id: 1
    size: 0.1
    frame: body
    pose: [0, 0, 0, 0]
  - id: 1
    size: 0.1
    frame: ground
    pose: [0, 0, 0, 0]
