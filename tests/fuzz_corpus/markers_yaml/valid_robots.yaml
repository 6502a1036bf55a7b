family: tag36h11
tags:
  - {id: 0, size: 0.08, frame: ground, pose: [-0.72, -0.38, 0, 0]}
  - {id: 1, size: 0.08, frame: ground, pose: [0.72, 0.38, 0, 1.5]}
robots:
  r0:
    tags:
      - {id: 10, size: 0.05, frame: body, pose: [0.05, 0, 0.1, 0]}
      - {id: 11, size: 0.05, frame: body, pose: [-0.05, 0, 0.1, 3.1]}
  robot_B-2:
    tags:
      - {id: 20, size: 0.05, frame: body, pose: [0, 0.05, 0.1, -1]}
