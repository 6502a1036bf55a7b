family: tag36h11
tags:
  - id: 0
    size: 0.08            # m, black border edge to edge
    frame: body           # body | ground
    pose: [0.0, 0.1, 0.05, 0.0]
  - id: 7
    size: 0.16
    frame: ground
    pose: [1.5, -2, 0, 3.14159]
