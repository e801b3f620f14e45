# The fault envelope's grid (`transplanter faults --grid benchmarks/fault_grid.yaml ...`):
# one fault at a time, in the units of sim.faults.FaultConfig (m, deg, K, grey levels, px).
camera_translation: [0.002, 0.005, 0.010]        # overhead camera off its calibration (x, m)
camera_rotation_deg: [0.5, 1.0, 2.0]             # ... tilted about the tray's x axis
head_camera_translation: [0.0005, 0.001, 0.002, 0.003]  # head camera off its mount (x, m)
head_camera_rotation_deg: [0.1, 0.3, 1.0]        # ... tilted about x
depth_noise: [0.0002, 0.0005, 0.001]             # both depth cameras, sigma (m)
depth_dropout: [0.05, 0.2, 0.5]                  # fraction of pixels without a return
tray_offset: [0.002, 0.005, 0.008, 0.015]        # the tray pushed after the photograph (x, m)
tray_yaw_deg: [0.5, 1.0, 2.0]                    # ... turned
light_intensity: [0.5, 0.7, 1.5, 2.0]            # the light box's lamps dimmer or brighter
light_temperature: [3000, 4500, 9000]            # ... warmer or cooler (K)
image_noise: [4, 8, 16]                          # overhead colour image, sigma (grey levels)
image_blur: [1, 2, 4]                            # ... Gaussian blur sigma (px)
lean_deg: [5, 10, 20]                            # every seedling leans after the photograph
slip_rate: [0.05, 0.1, 0.2]                      # a grip slips: the plug stays (per attempt)
drop_rate: [0.02, 0.05, 0.1]                     # the plug drops during the carry
break_rate: [0.02, 0.05, 0.1]                    # the plug breaks, its remnant stays
