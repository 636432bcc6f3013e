# π0.5 without touch (paper Table 1 row π0.5 = Table 2 "w/o tactile module").
defaults:
  - tau

model:
  tactile:
    enabled: false
