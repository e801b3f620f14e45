# Held-out trays whose stems stand upright (models/lrgn/MODEL_CARD.md, "Upright stems"): the
# stock's lean (sim.stock: up to 10 degrees of tilt on 128 cells) and the stem's bow set to 0,
# every other draw as it is, so that a seed grows the same seedlings as the held-out folders of
# `make data-top` with their stems upright; 4 mm label regions as models/lrgn/dataset.yaml.
#   transplanter dataset --out data/test-128-upright-r40 --trays 3 --tray-type 128 --seed 2000 \
#     --scenario benchmarks/upright_heldout.yaml --view top
world:
  label_region_radius: 0.004
  stem_tilt_max: 0.0
  stem_bow_max: 0.0
