sensors:
  - name: "a\x01\"b"
    position: [1, 2]
    scale: 1e-3
camera:
  sigma_x: 0.1
  sigma_y: 0.2
  sigma_xy: 0.3
noise:
