sensors:
  - position: [0, 0]
    scale: 0.001
