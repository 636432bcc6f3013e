# A converted TacAura (or any τ-format LeRobot v3) data set: python train.py data=tacaura data.root=DIR
defaults:
  - synthetic

root: ???
generator: null
batch_size: 32
num_workers: 8
augment: true
pin_memory: true
