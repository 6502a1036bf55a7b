%YAML:1.0
image_width: 0
image_height: 480
camera_matrix: [1, 0, 0, 0, 1, 0, 0, 0, 2]
distortion_coefficients: [0, 0, 0]
