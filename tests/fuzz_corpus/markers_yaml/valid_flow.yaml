tags:
  - {id: 3, size: 1e-2, frame: body, pose: [+1, -0, 0, -1.5]}
