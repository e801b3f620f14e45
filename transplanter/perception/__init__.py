"""LRGN perception: the grasp network, its labels, training, inference and evaluation.

Imports no Drake (training and evaluation run without a simulator). One concept per module:
  mobilenet.py   MobileNetV2 backbone with torchvision's state-dict names (load_imagenet)
  lrgn.py        LRGN (DRM, PAG, DGFM, MAM, AFFGA heads), LRGNConfig and its ablations
  encoding.py    dense labels <-> targets (region, K = 120 angle bins, width / 200), augmentation
  loss.py        sigmoid + BCE per head, 1 / 10 / 5
  data.py        GraspDataset over a `transplanter dataset` folder
  train.py       `transplanter train`: presets, exact resume, validation, checkpoints
  detector.py    GraspDetector: crops -> ranked candidates + empty-cell score
  evaluate.py    `transplanter evaluate`: rectangle-metric accuracy, empty cells, size, speed
  cornell.py     Cornell grasp dataset loader / converter
  model_card.py  ship a run's weights into models/lrgn/ with a model card
Submodules are imported explicitly (torch loads only where it is needed).
"""
