# box_in_cabinet's equal-wall-clock table (issue 18): bench/repro_cpu_wallclock.yaml, with each row's
# time per epoch taken from box_in_bin_disturbance's equal-epoch rows. box_in_cabinet's own rows ran
# under uneven load (Diffusion Policy left took 22.9 min, top 16.9 min, for the same work), while an
# epoch of a row is the same work on both tasks (same settings, same steps an epoch; reproduce.py
# checks both). So every row gets the same epochs on both judged tasks.
#   python bench/reproduce.py --task box_in_cabinet --tables table1,selection \
#       --size bench/repro_cpu_wallclock_cabinet.yaml --results bench/results/wallclock
base: repro_cpu_wallclock.yaml
budget: {wall_clock_s: 990, reference: bench/results, time_from: box_in_bin_disturbance}
