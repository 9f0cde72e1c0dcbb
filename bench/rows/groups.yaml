# Named argument lists the tables' rows share: `@name` in a row's args stands for the list here.
act: [--config, configs/decoders/act.yaml]
# The frozen-MV-MAE fast path (issue 19): contexts under no_grad, no L_MAE, each frame's context
# computed once (so one fixed crop per frame).
fast: [--model.init_args.freeze_mae=true, --model.init_args.context_cache=true, --data.init_args.random_crop=false]
# On the frozen path the (unused) selector's estimator must still need no backward through the MV-MAE.
unused: ["--model.init_args.objective_args={space: context}"]
agnostic: [--model.init_args.stage_two_at=1.0]      # the selector never switched on
heads: [--model.init_args.decoder_per_view=true]    # a decoder per camera
copies: [--model.init_args.phi_per_view=true]       # a phi (MV-MAE copy) per camera
cf: [--model.init_args.objective=counterfactual]
every: ["--model.init_args.objective_args={train_views: all}"]   # theta on every view
pairs: [--data.init_args.pairs=true]                # the chunk pairs of Eq. 5
