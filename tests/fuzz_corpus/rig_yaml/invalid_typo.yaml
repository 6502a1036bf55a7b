sensors:
  - position: [0, 0]
    scal: 1
