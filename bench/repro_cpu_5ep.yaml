# bench/repro_cpu.yaml with 5 policy epochs instead of 10 (issue 18's diagnosis of the one policy):
# a one-camera row trained on as many samples of its camera as the view-agnostic row, which draws
# one of two cameras per sample for 10 epochs, gets of each. Runs go to repro/<task>/epochs5/.
#   python bench/reproduce.py --task box_in_bin_disturbance --tables table1 --rows mae_diffusion_left \
#       --size bench/repro_cpu_5ep.yaml --results bench/results/epochs5
base: repro_cpu.yaml
policy:
  trainer: {max_epochs: 5}
subdir: epochs5
