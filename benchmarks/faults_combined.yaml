# Every fault at once, inside the envelope (docs/results.md, "Faults: the envelope"):
# `transplanter simulate --scenario benchmarks/faults_combined.yaml --seed 43`.
perception: {mode: lrgn}
verify: depth
faults:
  seed: 43
  camera_translation: [0.005, 0.003, 0.0]
  camera_rotation_deg: [0.5, 0.3, 0.0]
  head_camera_translation: [0.001, -0.0005, 0.0]
  head_camera_rotation_deg: [0.2, 0.1, 0.0]
  depth_noise: 0.0005
  depth_dropout: 0.1
  tray_offset: [0.003, -0.002]
  tray_yaw_deg: 0.5
  light_intensity: 0.7
  light_temperature: 4500
  image_noise: 8
  image_blur: 1
  lean_deg: 10
  lean_fraction: 0.3
