# The fixed CPU size of bench/reproduce.py (issue 7), chosen on baseline probes only (Diffusion
# Policy, ACT, MAE-Diffusion; never MAE-Select): see "How the CPU size was chosen" in
# docs/history/issues-7-18.md.
# Every policy row gets configs/<task>_<method>.yaml + configs/cpu.yaml + `policy` below (+ `resnet`
# for the ResNet rows, + `selector` for MAE-Select, + `diffusion` for the diffusion-decoder rows);
# the stage-0 MV-MAE gets configs/mae/<task>.yaml + configs/mae/cpu.yaml + `mae` below. Editing a
# part reruns the rows that read it (`mae`: the MAE rows and MAE-Select; `resnet`: the ResNet
# baselines of its decoder; `selector`: MAE-Select; `diffusion`: the rows with the diffusion
# decoder; `per_task.<task>`: the rows of that task, its parts laid over the ones above).
episodes: 50              # demonstrations, seeds 0..49 (the paper's 50)
collect_image_size: 72    # frames stored at the training image size (no resize)
jobs: 2                   # rows trained side by side, 1 thread each on 2 cores
policy:
  trainer: {max_epochs: 10, limit_train_batches: null, limit_val_batches: 4}
  data:
    # no random crop: at a few thousand steps the augmentation costs more than it gives
    init_args: {image_size: 72, crop_size: 64, random_crop: false, chunk_size: 20, batch_size: 32, num_workers: 0}
resnet:
  # ResNet-18 cut after its second stage (stride 8: an 8 x 8 map at 64 px, where the full trunk
  # leaves 2 x 2), its feature-map tokens (64 a view) for both decoders. Diffusion Policy used
  # spatial-softmax keypoints (32) until probe 11: with them it never reached the box (probes 5-8).
  diffusion: {out_dim: 64, spatial: tokens, stages: 2}
  act: {out_dim: 64, spatial: tokens, stages: 2}
diffusion:
  # The diffusion decoder's settings (Tables 1 and 3, and MAE-Select), on phone_on_base probes
  # 11-13: predicting the clean chunk instead of the noise (val L1 0.031 against 0.078 after 10
  # epochs; reached 100% against 15%), and no dropout (lifted 40%, placed 1/20, against 20%, 0/20).
  prediction_type: sample
  dropout: 0.0
mae:
  trainer: {max_epochs: 20, limit_train_batches: null, limit_val_batches: 4}
  data:
    init_args: {image_size: 72, crop_size: 64, batch_size: 32, num_workers: 0}
selector: {hidden: 64, heads: 4, depth: 2}   # the selector at the CPU MV-MAE's width
eval: {episodes: 50, seed: 100000}
per_task:
  # Additions for one task's rows only. On the box tasks, Diffusion Policy on the top camera
  # learned to read qpos and ignore the image (swapping in another episode's frames left its
  # chunks unchanged; reached 0/50): hiding qpos from half the training samples made it look
  # (reached 25%, placed 1/20, probe 15). Chosen on that baseline probe before any box-task
  # MAE-Select run; the box_in_bin_disturbance value is carried over, not probed.
  box_in_cabinet:
    policy: {model: {init_args: {state_dropout: 0.5}}}
  box_in_bin_disturbance:
    policy: {model: {init_args: {state_dropout: 0.5}}}
  # box_in_bin, the tuning task of issue 18, gets the judged box tasks' setting, fixed before its
  # first row ran.
  box_in_bin:
    policy: {model: {init_args: {state_dropout: 0.5}}}
  # box_in_bin_screen (not the paper's; a camera switch has room there) takes box_in_bin's setting,
  # fixed before its first row.
  box_in_bin_screen:
    policy: {model: {init_args: {state_dropout: 0.5}}}
