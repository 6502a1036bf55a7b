image_width: 1280
image_height: 720
camera_matrix: [900, 0, 640, 0, 900, 360, 0, 0, 1]
distortion_coefficients: [0, 0, 0, 0]
