# The envelope's edges (`transplanter faults --grid benchmarks/fault_grid_edges.yaml ...`): for
# each fault of benchmarks/fault_grid.yaml the largest level the machine picks at and, where
# the envelope has one, the first level beyond it, which must stop the tray. Units of
# sim.faults.FaultConfig (m, deg, K, grey levels, px).
camera_translation: [0.010]
camera_rotation_deg: [1.0, 2.0]
head_camera_translation: [0.001, 0.002]
head_camera_rotation_deg: [0.3, 1.0]
depth_noise: [0.001]
depth_dropout: [0.5]
tray_offset: [0.005, 0.008]
tray_yaw_deg: [1.0, 2.0]
light_intensity: [0.5, 2.0]
light_temperature: [3000, 9000]
image_noise: [16]
image_blur: [4]
lean_deg: [20]
slip_rate: [0.2]
drop_rate: [0.1]
break_rate: [0.1]
