# Training trays whose stems stand upright (models/lrgn/MODEL_CARD.md, "Upright stems"): the
# stock's lean and the stem's bow set to 0, the default 1.5 mm label regions of the training
# folders.
#   transplanter dataset --out data/train-128-upright6000-top --trays 40 --tray-type 128 \
#     --seed 6000 --scenario benchmarks/upright_train.yaml --view top
world:
  stem_tilt_max: 0.0
  stem_bow_max: 0.0
