# The equal-wall-clock tables of issue 18: bench/repro_cpu.yaml, with every row given the same
# training time instead of the same epochs. Each row trains for the whole epochs nearest to
# wall_clock_s at its own time per epoch in the equal-epoch results (bench/results/repro_<task>.json,
# rows run two side by side on this machine's 2 cores), so a rerun trains the same steps. 990 s is
# what the cheapest rows, Diffusion Policy on one camera, took for their 10 epochs: they are reused,
# and every costlier row gets fewer epochs. Runs go to repro/<task>/wallclock/.
#   python bench/reproduce.py --task box_in_bin_disturbance --tables table1,selection \
#       --size bench/repro_cpu_wallclock.yaml --results bench/results/wallclock
base: repro_cpu.yaml
budget: {wall_clock_s: 990, reference: bench/results}
subdir: wallclock
