sensors: &a
  - position: *a
    scale: -1
