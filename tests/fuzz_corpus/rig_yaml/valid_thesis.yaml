sensors:                  # one entry per OFS, in ofs.csv column order
  - name: ofs0
    position: [0.0, 0.259]  # m, in B
    mount_angle: 0.0        # rad
    scale: 0.0005           # m per count
    handedness: right       # right | left
  - name: ofs1
    position: [-0.224, -0.1295]
    mount_angle: 2.0943951023931953
    scale: 5.0e-04
    handedness: left
  - {name: "ofs 2", position: [0.224, -0.1295], mount_angle: -2.0943951023931953, scale: 0.0005}
noise:
  count_sigma: 0.5          # counts, per axis per reading
camera:
  sigma_xy: 0.0025          # m, used when camera.csv has no covariance
  sigma_yaw: 0.0062         # rad
