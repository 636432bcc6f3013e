# An analysis model, never a default (learnability ladder rung 3): π0.5's action head given TacAura-Sim's
# privileged object state and no image. Fields: tau.models.privileged.PrivilegedConfig.
# python train.py model=privileged   (the data set must record observation.privileged: data=sim does)
defaults:
  - /model_schema/privileged@_here_
  - _self_

_target_: tau.models.privileged.PrivilegedPolicy
backbone: ${backbone}
