# Selector objectives and the view-agnostic policy (issue 18).
order: 6
title: "Selector objectives and the view-agnostic policy (issue 18)"
rows:
  # The one policy for every view (the selector never switched on), evaluated on each camera, alone
  # and with each candidate fix of what sharing it costs: the seen view's context tokens flagged for
  # the decoder (mark_visible); chunk t alone (lambda1 = 0: whether the paper's weight on chunk t+T,
  # which never starts before step T, costs the first moves); a decoder per camera (whether sharing
  # the decoder costs the long moves); a decoder per camera without L_MAE (lambda2 = 0: whether
  # reconstructing every view holds back a phi that serves every camera); a decoder per camera whose
  # phi learns from one camera's action losses alone (phi_views: whether sharing phi costs the camera
  # it is trained for); and a decoder and a phi per camera (a copy of the MV-MAE for each camera, the
  # full-rank bound of any per-camera adapter).
  - {key: mae_agnostic, method: mae_select, label: One policy for every view, views: select, column: select, evals: all, args: ["@agnostic"]}
  - {key: mae_agnostic_mark, method: mae_select, label: "One policy for every view, seen view marked", views: select, column: select, evals: all, args: ["@agnostic", --model.init_args.mark_visible=true]}
  - {key: mae_agnostic_t, method: mae_select, label: "One policy for every view, chunk t only", views: select, column: select, evals: all, args: ["@agnostic", --model.init_args.lambda1=0.0]}
  - {key: mae_agnostic_heads, method: mae_select, label: "One policy for every view, a decoder per camera", views: select, column: select, evals: all, args: ["@agnostic", "@heads"]}
  - {key: mae_agnostic_heads_nomae, method: mae_select, label: "One policy for every view, a decoder per camera, no L_MAE", views: select, column: select, evals: all, args: ["@agnostic", "@heads", --model.init_args.lambda2=0.0]}
  - {each: {camera: cameras}, key: "mae_agnostic_heads_phi_{camera}", method: mae_select, label: "One policy for every view, a decoder per camera, phi from {camera} only", views: select, column: select, evals: all, args: ["@agnostic", "@heads", "--model.init_args.phi_views=[{camera}]"]}
  - {key: mae_agnostic_per_view, method: mae_select, label: "One policy for every view, a decoder and a phi per camera", views: select, column: select, evals: all, args: ["@agnostic", "@heads", "@copies"]}
  - {key: mae_select_cf, method: mae_select, label: "MAE-Select, counterfactual, theta on the chosen view", views: select, column: select, args: ["@cf"]}
  - {key: mae_select_cf_heads, method: mae_select, label: "MAE-Select, counterfactual, a decoder per camera", views: select, column: select, args: ["@cf", "@heads"]}
  - {key: mae_select_cf_per_view, method: mae_select, label: "MAE-Select, counterfactual, a decoder and a phi per camera", views: select, column: select, args: ["@cf", "@heads", "@copies"]}
  # Each camera's decoder and phi then learn chunk t+T from every sample, not only from those whose
  # camera was chosen: whether the per-camera policy's fewer samples are what it still loses.
  - {key: mae_select_cf_all_per_view, method: mae_select, label: "MAE-Select, counterfactual, a decoder and a phi per camera, theta on every view", views: select, column: select, args: ["@cf", "@heads", "@copies", "@every"]}
  # A diagnosis, not a candidate: with lambda1 = 1 each copy learns the action at weight 1 against its
  # share of L_MAE, as MAE-Diffusion on that camera does; whether that mix costs the copy the carry.
  - {key: mae_select_cf_all_per_view_l1, method: mae_select, label: "MAE-Select, counterfactual, a decoder and a phi per camera, theta on every view, lambda1 = 1", views: select, column: select, args: ["@cf", "@heads", "@copies", "@every", --model.init_args.lambda1=1.0]}
  # A diagnosis too: without the one gradient-norm clip over both cameras' copies, whether the `top`
  # copy's gradients shrink the `left` copy's steps.
  - {key: mae_select_cf_all_per_view_noclip, method: mae_select, label: "MAE-Select, counterfactual, a decoder and a phi per camera, theta on every view, no gradient clip", views: select, column: select, args: ["@cf", "@heads", "@copies", "@every", --trainer.gradient_clip_val=null]}
  # Each copy trained on chunk t of every sample, and in stage two on chunk t+T of every sample, at
  # the chunk-pair MAE-Diffusion row's weights (1 : lambda1 : L_MAE = 1 : 2 : 1, so lambda2 = 1/2).
  - {key: mae_select_cf_all_per_view_indep, method: mae_select, label: "MAE-Select, counterfactual, a decoder and a phi per camera, theta on every view, chunk t on every view, lambda2 = 1/2", views: select, column: select, args: ["@cf", "@heads", "@copies", "@every", --model.init_args.chunk_t_views=all, --model.init_args.lambda2=0.5]}
  # The row above with stage two from the first step: each copy learns exactly the chunk-pair
  # MAE-Diffusion row's loss from the first step.
  - {key: mae_select_cf_all_per_view_indep_s2, method: mae_select, label: "MAE-Select, counterfactual, a decoder and a phi per camera, theta on every view, chunk t on every view, lambda2 = 1/2, stage two from the start", views: select, column: select, args: ["@cf", "@heads", "@copies", "@every", --model.init_args.chunk_t_views=all, --model.init_args.lambda2=0.5, --model.init_args.stage_two_at=0.0]}
  - {key: mae_select_cf_all, method: mae_select, label: "MAE-Select, counterfactual, theta on every view", views: select, column: select, args: ["@cf", "@every"]}
  - {key: mae_select_ctx, method: mae_select, label: "MAE-Select, straight-through in context space", views: select, column: select, args: ["--model.init_args.objective_args={space: context}"]}
  # A diagnosis, not a method: MAE-Diffusion on one camera trained on the chunk pairs of Eq. 5, no
  # second camera and no selector: whether the two-chunk objective itself costs the carry.
  - {each: {camera: cameras}, key: "mae_diffusion_{camera}_pairs", method: mae_diffusion, label: "MAE-Diffusion on the chunk pairs of Eq. 5 (no selector)", views: ["{camera}"], column: "{camera}", args: ["@pairs"]}
  # Which part of the pairs costs the one-camera policy its own start: the pairs' sample index alone
  # (lambda1 = 0 leaves chunk t+T out), or the action terms' weight against L_MAE (lambda2 = 3 gives
  # the single-chunk row's 1 : 1).
  - {each: {camera: cameras}, key: "mae_diffusion_{camera}_pairs_t", method: mae_diffusion, label: "MAE-Diffusion on the chunk pairs of Eq. 5, chunk t only (lambda1 = 0)", views: ["{camera}"], column: "{camera}", args: ["@pairs", --model.init_args.lambda1=0.0]}
  - {each: {camera: cameras}, key: "mae_diffusion_{camera}_pairs_mae3", method: mae_diffusion, label: "MAE-Diffusion on the chunk pairs of Eq. 5, L_MAE at the single-chunk share (lambda2 = 3)", views: ["{camera}"], column: "{camera}", args: ["@pairs", --model.init_args.lambda2=3.0]}
  # Not the paper's method: the selector over one Diffusion Policy per camera, with the settings of
  # the best MAE-Select row above: whether a trained selector pays over a fixed hand-over.
  - {key: dp_select, method: dp_select, label: "DP-Select: a Diffusion Policy per camera, counterfactual selector (not the paper's)", views: select, column: select}
