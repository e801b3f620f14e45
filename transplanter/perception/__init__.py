"""LRGN perception: the grasp network, its labels, training, inference and evaluation.

Imports no Drake (training and evaluation run without a simulator). One concept per module:
  mobilenet.py   MobileNetV2 backbone with torchvision's state-dict names (load_imagenet)
  lrgn.py        LRGN (DRM, PAG, DGFM, MAM, AFFGA heads), LRGNConfig and its ablations
  encoding.py    dense labels <-> targets (region, K = 120 angle bins, width / 200), augmentation
  loss.py        sigmoid + BCE per head, 1 / 10 / 5
  data.py        GraspDataset over a `transplanter dataset` folder
  train.py       `transplanter train`: presets, exact resume, validation, checkpoints
  decoding.py    Detector: crops -> network input, logit maps -> ranked candidates + empty-cell
                 score, in numpy (no torch): the one decoder of every backend
  detector.py    GraspDetector: Detector on the network in torch; checkpoints
  onnx_model.py  export to ONNX, OnnxDetector (onnxruntime), open_detector of any weights
  evaluate.py    `transplanter evaluate`: rectangle-metric accuracy, empty cells, size, speed
  cornell.py     Cornell grasp dataset loader / converter
  grconvnet.py   GR-ConvNet, a baseline of the paper's Table 3 (`train --variant grconvnet`)
  ggcnn2.py      GG-CNN2, another (`train --variant ggcnn2`)
  precision.py   fp32 or bf16, by what the device runs fast
  exposure.py    the image corrected to the light box's light on the tray's deck
  pack.py, shards.py, device_job.py   the GPU training job (tools/device_train.sh)
  model_card.py  a run's compact weights, their evaluation and facts sheet (`make weights`)
Submodules are imported explicitly (torch loads only where it is needed).
"""
