# bench/repro_cpu_suite.yaml with 30 policy epochs instead of 10: the plateau probe of the suite's
# tuning task. At 10 epochs Diffusion Policy on peek_pick still lowered its validation loss by 8-15%
# over its last three epochs and placed 7/50 and 0/50 (left75, left30; seed 0): it lifted the box in
# 25 of the 32 episodes where left75 sees it, and then did not place it. The epoch where this probe's
# last three epochs come within 5% sets the suite's budget, before any judged suite row runs.
#   python -m bench reproduce --task peek_pick --tables table1 --rows dp_left75 \
#       --size bench/repro_cpu_suite_30ep.yaml --results bench/results/suite_epochs30
base: repro_cpu_suite.yaml
policy:
  trainer: {max_epochs: 30}
subdir: suite_epochs30
