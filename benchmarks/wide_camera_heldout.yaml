# Held-out trays seen through a wider lens on the paper's 3072 x 2048 sensor
# (models/lrgn/MODEL_CARD.md, "What the tray camera does not see"): vertical field of view 48
# degrees instead of 40.86, so that the crowns of the end columns stay in the image (4.6 px/mm
# on the rim instead of 5.5). The alternative to the default camera's wider sensor (sim.camera),
# which keeps 5.5 px/mm; 4 mm label regions as models/lrgn/dataset.yaml.
#   transplanter dataset --out data/test-128-wide48-r40 --trays 3 --tray-type 128 --seed 2000 \
#     --scenario benchmarks/wide_camera_heldout.yaml --view top
world:
  label_region_radius: 0.004
camera:
  width: 3072
  fov_y_deg: 48.0
