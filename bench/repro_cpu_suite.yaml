# The view-choice suite (issue 46): bench/repro_cpu.yaml's CPU size on peek_pick, peek_bin and
# peek_two_bins, with validation seeds, so that "the best fixed camera" is chosen on seeds 200000-
# 200049 and reported on the test seeds 100000-100049. Every suite row hides qpos from half its
# training samples (state_dropout 0.5), as the box tasks' rows do: the hidden object's position is in
# no joint, so only the image tells it. Fixed before any suite row ran; peek_pick tunes, the others
# judge.
#   python -m bench reproduce --task peek_pick --tables table1 --rows dp_left75,dp_left30,dp_right30,dp_right75 \
#       --size bench/repro_cpu_suite.yaml --results bench/results/suite --train-seeds 0,1,2
base: repro_cpu.yaml
eval: {episodes: 50, seed: 100000, validation_seed: 200000, validation_episodes: 50}
per_task:
  peek_pick:
    policy: {model: {init_args: {state_dropout: 0.5}}}
  peek_bin:
    policy: {model: {init_args: {state_dropout: 0.5}}}
  peek_two_bins:
    policy: {model: {init_args: {state_dropout: 0.5}}}
