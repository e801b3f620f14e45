# The scenario of the datasets that `make data` renders (models/lrgn/MODEL_CARD.md): labels hold
# every collision-free grasp centre within 4 mm of the oracle's point (the default is 1.5 mm).
world:
  label_region_radius: 0.004
