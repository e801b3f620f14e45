# What registration prevents (`transplanter faults --no-registration --grid
# benchmarks/fault_grid_unregistered.yaml ...`): the faults it measures, run without it.
camera_rotation_deg: [0.5, 1.0, 2.0]
head_camera_translation: [0.0005, 0.001, 0.002, 0.003]
tray_offset: [0.002, 0.005, 0.008, 0.015]
tray_yaw_deg: [0.5, 1.0, 2.0]
