"""Generate the experiment configs of Tables 1-3: ``configs/<task>_<method>.yaml``.

Every experiment is a task (data, cameras, chunk, epochs) times a method (observation encoder,
decoder, selector or fixed views). Both tables live here, so the configs cannot drift apart;
``tests/test_configs.py`` fails when a committed config differs from what this script writes.

    python scripts/make_configs.py          # rewrite configs/*.yaml
    python scripts/make_configs.py --check  # exit 1 if any differs

Adding a task: one entry in TASKS (and its file in maeselect/sim/); a task of the view-choice suite
goes in SUITE, which also writes its configs/mae/<task>.yaml (the other tasks' are kept by hand).
Adding a decoder: one file in maeselect/models/decoders/ and one entry in DECODERS (written to
configs/decoders/<name>.yaml).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

# task id -> what the paper uses for it (Sec. 4.3): cameras (first, second), chunk T, epochs.
# (No state or action dims: the CLI reads them from the data, or from the task before collection.)
TASKS: dict[str, dict] = {
    "insertion": dict(cameras=["top", "front"], chunk=100, epochs=1000),
    "box_in_cabinet": dict(cameras=["top", "left"], chunk=100, epochs=1000),
    "box_in_bin": dict(cameras=["top", "left"], chunk=100, epochs=1000),
    "box_in_bin_disturbance": dict(cameras=["top", "left"], chunk=100, epochs=1000),
    # Not the paper's: box_in_bin with the bin hidden from `left` (maeselect/sim/box_tasks.py).
    "box_in_bin_screen": dict(cameras=["top", "left"], chunk=100, epochs=1000),
    # RLBench tasks (MuJoCo stand-ins, maeselect/sim/rlbench_tasks.py): T = 20, 600 epochs.
    "phone_on_base": dict(cameras=["front", "wrist"], chunk=20, epochs=600),
    "pick_up_cup": dict(cameras=["front", "wrist"], chunk=20, epochs=600),
    "take_umbrella": dict(cameras=["front", "wrist"], chunk=20, epochs=600),
    "unplug_charger": dict(cameras=["top", "wrist"], chunk=20, epochs=600),
}
# The view-choice suite (not the paper's; maeselect/sim/view_suite.py): every candidate camera on the
# arc, chunk 20 as the RLBench tasks (a 200-step episode holds ten chunks to choose for). Its fixed-view
# configs look from one camera (views): there the fixed camera, not a camera set, is the baseline.
# Methods: what the headroom rows need (a fixed camera, MAE-Diffusion, the two selectors), not ACT.
SUITE: dict[str, dict] = {
    "peek_pick": dict(
        cameras=["left75", "left30", "right30", "right75"], views=["left30"], chunk=20, epochs=600
    ),
    "peek_bin": dict(
        cameras=["left75", "left30", "right30", "right75"], views=["left30"], chunk=20, epochs=600
    ),
    "peek_two_bins": dict(
        cameras=["left95", "left70", "left45", "left20", "right20", "right45", "right70", "right95"],
        views=["left45"],
        chunk=20,
        epochs=600,
    ),
}
SUITE_METHODS = ("dp", "mae_diffusion", "mae_select", "dp_select")
TASKS.update(SUITE)

DECODERS: dict[str, dict] = {
    # Diffusion Policy's transformer denoiser sizes; DDPM 100 steps for training, DDIM 10 to sample.
    "diffusion": dict(
        decoder={
            "class_path": "maeselect.models.decoders.diffusion.DiffusionDecoder",
            "init_args": dict(
                hidden_dim=256, layers=8, heads=4, dropout=0.1, num_train_steps=100, num_inference_steps=10
            ),
        },
        normalization="minmax",
        lr=1.0e-4,
        weight_decay=1.0e-6,
    ),
    # ACT's defaults: width 512, 4 encoder layers, 7 decoder layers (all used), FFN 3200, KL 10.
    "act": dict(
        decoder={
            "class_path": "maeselect.models.decoders.act.ACTDecoder",
            "init_args": dict(
                hidden_dim=512,
                heads=8,
                encoder_layers=4,
                memory_layers=4,
                layers=7,
                ffn_dim=3200,
                dropout=0.1,
                latent_dim=32,
                kl_weight=10.0,
            ),
        },
        normalization="meanstd",
        lr=1.0e-5,
        weight_decay=1.0e-4,
    ),
}

# method -> (observation, decoder, selector?, comment). Fixed-view methods see both cameras by
# default; a single-view row of Table 1 adds e.g. --model.init_args.views [top].
METHODS: dict[str, tuple[str, str, bool, str]] = {
    "dp": ("resnet", "diffusion", False, "Diffusion Policy: ResNet-18 (GroupNorm) per view + diffusion"),
    "mae_diffusion": ("mae_context", "diffusion", False, "MAE-Diffusion: MV-MAE context C_t + diffusion"),
    "mae_encoder": ("mae_encoder", "diffusion", False, "MAE-Encoder (Table 3): MV-MAE encoder tokens only"),
    "act": ("resnet", "act", False, "ACT (Table 2): ResNet-18 backbone + CVAE transformer"),
    "mae_act": ("mae_context", "act", False, "MAE-ACT (Table 2): MV-MAE context C_t + ACT decoder"),
    "mae_select": (
        "mae_context",
        "diffusion",
        True,
        "MAE-Select (Algorithm 1): MV-MAE + diffusion + selector",
    ),
    "dp_select": (
        "resnet",
        "diffusion",
        True,
        "DP-Select (not the paper's method): a Diffusion Policy per camera (its own ResNet-18 and\n"
        "diffusion decoder) + a viewpoint selector trained by the counterfactual objective",
    ),
}
# DP-Select's parts beyond the selector: one ResNet and one decoder per camera, the selector trained
# on the exact per-camera comparison, and every camera's policy trained on chunk t+T. These are the
# settings of the best MAE-Select variant of issue 18, fixed there before DP-Select existed.
DP_SELECT = dict(
    decoder_per_view=True,
    phi_per_view=True,
    objective="counterfactual",
    objective_args={"train_views": "all"},
)

# The paper's image pipeline at full scale: 224x224 network input. Frames are rendered at 240 and
# randomly cropped to 224 in training (centre crop in evaluation), as Diffusion Policy crops.
FRAME, CROP = 240, 224
MVMAE_PAPER = dict(
    patch_size=16,
    stem="conv",
    embed_dim=512,
    depth=12,
    num_heads=8,
    decoder_embed_dim=512,
    decoder_depth=8,
    decoder_num_heads=8,
    mask_ratio=0.9,
    masked_views=1,
)


LATEST = {
    # last.ckpt after every epoch, so a crashed run resumes (--ckpt_path last) losing at most one.
    # Not save_last on the callback above: Lightning 2.6 writes last.ckpt only when that callback
    # saves, i.e. every 100 epochs.
    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
    "init_args": {"filename": "last", "every_n_epochs": 1, "save_top_k": 1},
}


def trainer(task: str, method: str, epochs: int) -> dict:
    return {
        "max_epochs": epochs,
        "log_every_n_steps": 10,
        "gradient_clip_val": 1.0,
        "callbacks": [
            {
                # The paper evaluates the best of the last three checkpoints, 100 epochs apart.
                "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                "init_args": {
                    "filename": "{epoch:04d}",
                    "every_n_epochs": 100,
                    "save_top_k": 3,
                    "monitor": "epoch",
                    "mode": "max",
                },
            },
            LATEST,
            {
                # Closed-loop success during training: loss does not predict it.
                "class_path": "maeselect.eval.callback.EvalCallback",
                "init_args": {"every_n_epochs": 100, "episodes": 10},
            },
        ],
    }


def experiment(task: str, method: str) -> dict:
    t = TASKS[task]
    observation, decoder, select, _ = METHODS[method]
    dec = DECODERS[decoder]
    model = {
        "decoder": dec["decoder"],
        "observation": observation,
        # state_dim / action_dim: left to the CLI, which reads them from the data (or the task)
        "normalization": dec["normalization"],
        "lr": dec["lr"],
        "weight_decay": dec["weight_decay"],
        "warmup_steps": 500,
    }
    if observation.startswith("mae"):
        # Written by: python cli.py fit --config configs/mae/<task>.yaml
        model["mae_ckpt"] = f"runs/mae/{task}/last.ckpt"
    if observation == "resnet":
        model["resnet"] = {"out_dim": 512, "spatial": "softmax" if decoder == "diffusion" else "tokens"}
    lambda2 = 1.0 if observation.startswith("mae") else 0.0  # L_MAE only where there is an MV-MAE
    if select:
        model["selector"] = {
            "class_path": "maeselect.models.selector.ViewSelector",
            "init_args": {"hidden": 256, "depth": 2, "heads": 4},
        }
        model.update(lambda1=2.0, lambda2=lambda2, stage_two_at=0.5)
        if method == "dp_select":
            model.update(DP_SELECT)
    else:
        model["views"] = list(t.get("views", t["cameras"]))
        model["lambda2"] = lambda2
    return {
        "seed_everything": 0,
        "trainer": trainer(task, method, t["epochs"]),
        "model": {"class_path": "maeselect.policy_module.PolicyModule", "init_args": model},
        "data": {
            "class_path": "maeselect.data.ChunkDataModule",
            "init_args": {
                "data_dir": f"data/{task}",
                "task": task,
                "episodes": 50,
                "cameras": list(t["cameras"]),
                "chunk_size": t["chunk"],
                "image_size": FRAME,
                "crop_size": CROP,
                "batch_size": 32,
                "num_workers": 4,
                "pairs": select,
            },
        },
    }


CPU_OVERLAY = {
    "trainer": {"max_epochs": 4, "limit_train_batches": 10, "limit_val_batches": 2, "log_every_n_steps": 5},
    "model": {
        "init_args": {
            "mae_ckpt": None,
            "mvmae": dict(
                patch_size=8,
                stem="conv",
                embed_dim=64,
                depth=2,
                num_heads=4,
                decoder_embed_dim=64,
                decoder_depth=1,
                decoder_num_heads=4,
                mask_ratio=0.75,
                masked_views=1,
            ),
            "resnet": {"out_dim": 64, "spatial": "avg"},
            "decoder": {"init_args": {"hidden_dim": 64, "heads": 4, "ffn_dim": 128, "layers": 2}},
            # Read by MAE-Select only: the fixed-view configs have no selector, and maeselect.train
            # drops these options there (they would otherwise name no class).
            "selector": {"init_args": {"hidden": 64, "heads": 4, "depth": 2}},
            "warmup_steps": 10,
            "lr": 1.0e-3,
        }
    },
    "data": {
        "init_args": {
            "image_size": 72,
            "crop_size": 64,
            "episodes": 6,
            "batch_size": 16,
            "num_workers": 0,
            "collect_workers": 2,
        }
    },
}


def mae_experiment(task: str) -> dict:
    """configs/mae/<task>.yaml of a suite task: MV-MAE pretraining at the paper's values on every
    candidate camera. ``masked_views`` is V - 1 (the paper's 1 of 2): pretraining removes all views
    but one, as a robot with one movable camera observes at run time."""
    t = TASKS[task]
    views = len(t["cameras"])
    mvmae = {"num_views": views, "image_size": CROP, **{k: v for k, v in MVMAE_PAPER.items()}}
    mvmae.update(mlp_ratio=4.0, masked_views=views - 1, target="pixels", loss_on="all")
    runs = f"runs/mae/{task}"
    return {
        "seed_everything": 0,
        "trainer": {
            "max_epochs": 100,
            "log_every_n_steps": 10,
            "check_val_every_n_epoch": 1,
            "gradient_clip_val": 1.0,
            "callbacks": [
                {
                    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                    "init_args": {
                        "dirpath": runs,
                        "filename": "mae-{epoch:03d}",
                        "monitor": "val/loss",
                        "mode": "min",
                        "save_top_k": 1,
                    },
                },
                {
                    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                    "init_args": {"dirpath": runs, "filename": "last", "every_n_epochs": 1, "save_top_k": 1},
                },
                {
                    "class_path": "lightning.pytorch.callbacks.LearningRateMonitor",
                    "init_args": {"logging_interval": "step"},
                },
            ],
        },
        "model": {
            "class_path": "maeselect.pretrain.MAEPretrainModule",
            "init_args": {
                "mae": {"class_path": "maeselect.models.mvmae.MVMAE", "init_args": mvmae},
                "lr": 1.5e-4,
                "weight_decay": 0.05,
                "betas": [0.9, 0.95],
                "warmup_epochs": 5,
                "min_lr_ratio": 0.0,
                "qpos_norm": "minmax",
                "image_log_every_n_epochs": 5,
                "image_log_samples": 4,
            },
        },
        "data": {
            "class_path": "maeselect.data.ChunkDataModule",
            "init_args": {
                "data_dir": f"data/{task}",
                "task": task,
                "cameras": list(t["cameras"]),
                "chunk_size": t["chunk"],
                "image_size": FRAME,
                "crop_size": CROP,
                "batch_size": 128,
                "num_workers": 4,
                "pairs": False,
                "episodes": 50,
            },
        },
    }


def header(text: str) -> str:
    return "".join(f"# {line}\n" if line else "#\n" for line in text.strip().splitlines())


def render(config: dict, comment: str) -> str:
    return header(comment) + yaml.safe_dump(config, sort_keys=False, default_flow_style=None, width=110)


def files() -> dict[Path, str]:
    out: dict[Path, str] = {}
    for task in TASKS:
        for method, (_, _, _, what) in METHODS.items():
            if task in SUITE and method not in SUITE_METHODS:
                continue
            cams = TASKS[task]["cameras"]
            usage = f"python cli.py fit --config configs/{task}_{method}.yaml"
            extra = (
                ""
                if METHODS[method][2]
                else (
                    f"\nsingle view (Table 1 columns): add --model.init_args.views [{cams[0]}] or [{cams[1]}]"
                )
            )
            if task in SUITE and not METHODS[method][2]:
                fixed = TASKS[task]["views"]
                extra = f"\nfixed view {fixed}: another with --model.init_args.views [{cams[0]}]"
            out[CONFIGS / f"{task}_{method}.yaml"] = render(
                experiment(task, method),
                f"{what}, task {task}, cameras {cams}. Generated by scripts/make_configs.py: edit there.\n"
                f"{usage}\nCPU size: add --config configs/cpu.yaml{extra}",
            )
    for task in SUITE:
        cams = TASKS[task]["cameras"]
        out[CONFIGS / "mae" / f"{task}.yaml"] = render(
            mae_experiment(task),
            f"MV-MAE pretraining, {task} (the view-choice suite, maeselect/sim/view_suite.py; not one of\n"
            f"the paper's tasks), its {len(cams)} cameras {cams}.\n"
            "Paper values (Sec. 3.2, 4.3) but masked_views V - 1: pretraining keeps one whole view, as the\n"
            "robot observes one at run time (the paper's 1 of 2).\n"
            "Generated by scripts/make_configs.py: edit there.\n"
            f"  python cli.py fit --config configs/mae/{task}.yaml  # GPU, paper size\n"
            f"  python cli.py fit --config configs/mae/{task}.yaml --config configs/mae/cpu.yaml  # CPU\n"
            f"The checkpoint the joint stage loads: runs/mae/{task}/last.ckpt.",
        )
    # The design card's example: MAE-Select with the diffusion decoder on insertion, paper scale.
    out[CONFIGS / "act_insertion.yaml"] = render(
        experiment("insertion", "mae_select"),
        "MAE-Select with the diffusion decoder on ACT's Bimanual Insertion (paper scale: T = 100,\n"
        "1000 epochs, batch 32, 224x224, views top + front).\n"
        "Generated by scripts/make_configs.py: edit there.\n"
        "python cli.py fit --config configs/act_insertion.yaml   (needs runs/mae/insertion/last.ckpt)\n"
        "swap the decoder: add --config configs/decoders/act.yaml; CPU size: add --config configs/cpu.yaml",
    )
    for name, dec in DECODERS.items():
        overlay = {
            "model": {"init_args": {k: dec[k] for k in ("decoder", "normalization", "lr", "weight_decay")}}
        }
        out[CONFIGS / "decoders" / f"{name}.yaml"] = render(
            overlay,
            f"Swap any experiment's action decoder to {name}: add --config configs/decoders/{name}.yaml",
        )
    out[CONFIGS / "cpu.yaml"] = render(
        CPU_OVERLAY,
        "CPU overlay: shrinks any policy experiment to minutes on 2 cores (72 px frames cropped to 64,\n"
        "a fresh tiny MV-MAE unless --model.init_args.mae_ckpt names a CPU-size pretraining checkpoint,\n"
        "tiny decoders and selector, 6 episodes, 4 short epochs). Put it after the experiment (and\n"
        "decoder) config.\n"
        "Generated by scripts/make_configs.py: edit there.",
    )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--check", action="store_true", help="exit 1 when a config on disk differs")
    args = p.parse_args(argv)
    stale = []
    for path, text in files().items():
        if path.exists() and path.read_text() == text:
            continue
        stale.append(path)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(text)
            tmp.replace(path)
    if args.check and stale:
        print("stale configs (run python scripts/make_configs.py):", *map(str, stale), sep="\n  ")
        return 1
    print(f"{len(stale)} config(s) {'stale' if args.check else 'written'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
