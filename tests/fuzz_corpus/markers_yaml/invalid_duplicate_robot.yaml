tags:
  - {id: 0, size: 0.08, frame: ground, pose: [0, 0, 0, 0]}
robots:
  r0:
    tags:
      - {id: 10, size: 0.05, frame: body, pose: [0, 0, 0.1, 0]}
  r0:
    tags:
      - {id: 11, size: 0.05, frame: body, pose: [0, 0, 0.1, 0]}
