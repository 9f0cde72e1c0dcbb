# bench/repro_cpu.yaml with 16 policy epochs instead of 10 (issue 18, Part 4: the plateau budget).
# 16 is where the best fixed row of the tuning task box_in_bin (MAE-Diffusion left, 30 epochs,
# bench/results/epochs30) met the plateau criterion, its last three epochs within 5%: its val/loss at
# epoch 14 and its chunk L1 at epoch 16. It was fixed there, before any judged row ran at this size.
# The demonstrations and the MV-MAE are the equal-epoch table's; runs go to repro/<task>/epochs16/.
#   python bench/reproduce.py --task box_in_bin_disturbance --tables table1,selection \
#       --rows mae_diffusion_left,mae_select_cf_all_per_view \
#       --size bench/repro_cpu_16ep.yaml --results bench/results/epochs16
base: repro_cpu.yaml
policy:
  trainer: {max_epochs: 16}
subdir: epochs16
