sensors:
  - position: [0, 0]
    scale: 1e200
noise:
  count_sigma: 1e300
