# bench/repro_cpu_16ep.yaml on another camera pair: top and the wrist camera (issue 18, Part 2.4).
# bench/view_visibility.py found this pair on box_in_cabinet to be one where each camera is blind
# where the other sees: top loses the box under the cabinet's roof (66% of those steps, 0% once
# placed), the wrist camera sees it there in every step but misses it in half of the start steps.
# So here a camera schedule, and a selector, have room to beat a fixed camera. Fixed before any
# row ran on this pair; every other setting is the 16-epoch tables'.
#   python bench/reproduce.py --task box_in_cabinet --tables table1,selection \
#       --size bench/repro_cpu_16ep_top_wrist.yaml --results bench/results/top_wrist
base: repro_cpu_16ep.yaml
cameras: [top, wrist]
