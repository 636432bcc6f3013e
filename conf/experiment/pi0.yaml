# @package _global_
# Paper Table 1 row π0 (tau/models/pi0; tau/models/table1.py).
# python train.py experiment=pi0 data.root=DIR   (the paper's recipe for every row: 30k steps, bf16 GPU; π0's
# reference size, backbone=pi0, as the other rows take pi05; backbone.init=<π0 weights> backbone.tokenizer_path=...
# for the pretrained base, README "Pretrained weights")
defaults:
  - override /backbone: pi0
  - override /model: pi0
  - override /data: tacaura
  - override /optim: paper
  - override /trainer: gpu

tags: [pi0]
