"""The one builder of ``cli.py fit`` arguments that every bench tool uses.

A bench fit is always the same shape: experiment configs laid over each other (later ones override
earlier ones, as Lightning CLI reads them), then the options a tool sets per run: the data folder and
its episode count, the cameras, a logger, the seed, the epochs, the fixed views, the MV-MAE
checkpoint, and the tool's own extra arguments last (so a tool's override always wins). Keeping the
order in one place keeps two tools that train "the same row" training the same thing.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from bench.paths import ROOT

CLI = ROOT / "cli.py"

NO_LOGGER: tuple[str, ...] = ("--trainer.logger=false",)
"""No logger at all (a timing or profiling fit that keeps no curves)."""


def csv_logger(folder: Path) -> list[str]:
    """Loss curves as CSV in ``folder`` (no W&B process per run; LearningRateMonitor needs a logger);
    checkpoints go there too."""
    return [
        "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
        f"--trainer.logger.save_dir={folder}",
        "--trainer.logger.version=0",  # a resumed fit keeps its checkpoints and log in version_0
        "--trainer.enable_progress_bar=false",
        f"--trainer.default_root_dir={folder}",
    ]


def split_configs(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """The leading ``--config <file>`` pairs of ``args`` (a decoder config a row adds) and the rest.
    A row's own config files must go before the CPU overlays so that those still set the size."""
    configs, rest = [], list(args)
    while rest[:1] == ["--config"]:
        if len(rest) < 2:
            raise ValueError(f"fit: '--config' without a file in {list(args)}")
        configs.append(rest[1])
        rest = rest[2:]
    return configs, rest


def fit_args(
    configs: Sequence[str | Path],
    *,
    data_dir: Path | str | None = None,
    episodes: int | None = None,
    cameras: Sequence[str] | None = None,
    logger: Sequence[str] = (),
    seed: int | None = None,
    epochs: int | None = None,
    views: Sequence[str] | None = None,
    mae_ckpt: str | Path | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    """The arguments after ``cli.py fit``.

    ``configs``: config files, relative ones under the repository root, in override order.
    ``cameras``: the data's cameras when they are not the config's own pair. ``seed``: the
    ``seed_everything`` of the fit (None: the config's, 0 in every ``configs/*.yaml``). ``epochs``
    replaces the configs' ``max_epochs``. ``views``: fixed cameras of the policy (None: the config's,
    e.g. MAE-Select's choice). ``mae_ckpt``: the stage-0 MV-MAE to load (``"null"``: a fresh one).
    ``extra`` comes last, so it overrides everything before it.
    """
    if not configs:
        raise ValueError("fit: at least one config file is needed")
    args: list[str] = []
    for c in configs:
        path = Path(c)
        args += ["--config", str(path if path.is_absolute() else ROOT / path)]
    if data_dir is not None:
        args.append(f"--data.init_args.data_dir={data_dir}")
    if episodes is not None:
        args.append(f"--data.init_args.episodes={episodes}")
    if cameras:
        args.append(f"--data.init_args.cameras=[{','.join(cameras)}]")
    args += list(logger)
    if seed is not None:
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"fit: seed must be a non-negative integer, got {seed!r}")
        args.append(f"--seed_everything={seed}")
    if epochs is not None:
        args.append(f"--trainer.max_epochs={epochs}")
    if views is not None:
        if not views:
            raise ValueError("fit: views must name at least one camera (None for the config's own)")
        args.append(f"--model.init_args.views=[{','.join(views)}]")
    if mae_ckpt is not None:
        args.append(f"--model.init_args.mae_ckpt={mae_ckpt}")
    return args + list(extra)


def fit_command(configs: Sequence[str | Path], **options) -> list[str]:
    """``python cli.py fit`` with :func:`fit_args` (same options): a command for a child process."""
    return [sys.executable, str(CLI), "fit", *fit_args(configs, **options)]
