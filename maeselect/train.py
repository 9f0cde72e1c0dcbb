"""The Lightning CLI behind ``python cli.py fit|validate|test --config ...``.

Defaults every run gets unless its config says otherwise:

- ``WandbLogger`` in offline mode, ``save_dir: runs``, ``project: maeselect`` (sync later with
  ``wandb sync runs/wandb/offline-run-*``);
- (in the experiment configs, ``scripts/make_configs.py``) a ``ModelCheckpoint`` every 100 epochs
  keeping the last three (the paper evaluates the best of the last three checkpoints, saved 100
  epochs apart), a second one rewriting ``last.ckpt`` after every epoch (so ``--ckpt_path last``
  resumes a crashed run), and the closed-loop evaluation callback;
- the config of each run saved beside its checkpoints, overwriting a stale one, so repeated runs
  never trip over an existing ``config.yaml``.

The data module's camera set, chunk size, image sizes and task are linked into the model's
arguments, so a config names them once (under ``data``). What a config leaves unset is read from
the data before the classes are built (:func:`infer_from_data`): the cameras (``data.cameras:
null``) and the model's ``state_dim`` and ``action_dim`` (when no config or flag names them).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

import maeselect  # noqa: F401  (MUJOCO_GL before mujoco)

os.environ.setdefault("WANDB_MODE", "offline")

import lightning as L  # noqa: E402
import yaml  # noqa: E402
from jsonargparse import DefaultHelpFormatter, Namespace  # noqa: E402
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI  # noqa: E402

from maeselect import quiet  # noqa: E402

TRAIN_SEED_KEY = "seed_everything"
"""Checkpoint entry with the run's ``seed_everything`` (its training seed), read by ``cli.py eval``."""


def _network_size(image_size: int, crop_size: int | None) -> int:
    """The side of the images the networks see: the crop when cropping, else the frame."""
    return crop_size or image_size


class MAESelectCLI(LightningCLI):
    """LightningCLI with the data-to-model links of maeselect."""

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.link_arguments("data.init_args.cameras", "model.init_args.cameras")
        parser.link_arguments("data.init_args.chunk_size", "model.init_args.chunk_size")
        parser.link_arguments("data.init_args.image_size", "model.init_args.frame_size")
        parser.link_arguments(
            ("data.init_args.image_size", "data.init_args.crop_size"),
            "model.init_args.image_size",
            compute_fn=_network_size,
        )
        parser.link_arguments("data.init_args.task", "model.init_args.task")

    exit_on_error = True
    """False (``cli.py``): a bad option raises ArgumentError for :func:`main` to shorten, instead of
    jsonargparse printing its whole usage."""

    def init_parser(self, **kwargs) -> LightningArgumentParser:
        return super().init_parser(**{"exit_on_error": self.exit_on_error, **kwargs})

    def parse_arguments(self, parser: LightningArgumentParser, args) -> None:
        self._raw_args = list(sys.argv[1:] if args is None else args) if not isinstance(args, dict) else []
        try:
            super().parse_arguments(parser, args)
        except argparse.ArgumentError as e:
            # What main() needs to name the closest valid options.
            e.maeselect_parsers = getattr(self, "_subcommand_parsers", {}) or {None: parser}
            e.maeselect_args = self._raw_args
            raise
        self._explicit = explicit_options(parser, args)

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand] if self.subcommand else self.config
        drop_unnamed_selector(config, getattr(self, "_raw_args", []))
        check_inputs(config)
        infer_from_data(config, self._explicit)

    def instantiate_trainer(self, **kwargs) -> L.Trainer:
        trainer = super().instantiate_trainer(**kwargs)
        quiet.quiet_wandb(trainer)
        # After _set_seed: a config's `seed_everything: true` has become the drawn integer by now.
        seed = self._get(self.config, "seed_everything")
        if isinstance(seed, int) and not isinstance(seed, bool):
            trainer.callbacks.append(RecordTrainSeed(seed))
        return trainer

    def before_fit(self) -> None:
        check_output_dirs(self.trainer)


class RecordTrainSeed(L.Callback):
    """Writes the run's training seed into every checkpoint (``ckpt["seed_everything"]``), so that an
    evaluation can say which training of a row it measured (eval.json's ``train_seed``)."""

    def __init__(self, seed: int):
        self.seed = int(seed)

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict) -> None:
        checkpoint[TRAIN_SEED_KEY] = self.seed


def drop_unnamed_selector(config, args: list) -> None:
    """Drop selector options that no config file or flag gives a class to.

    ``configs/cpu.yaml`` sizes the selector for MAE-Select; laid over a fixed-view baseline, whose
    config has no selector, jsonargparse would build a ViewSelector from those options alone. So a
    run has a selector only when a ``--config`` file or a flag names its ``class_path``.
    """
    if config.get("model.init_args.selector") is None:
        return
    for source in config.get("config") or []:
        try:
            text = Path(os.fspath(source)).read_text()
        except (OSError, TypeError):
            return  # a config given inline or unreadable here: keep what the parser built
        selector = (((yaml.safe_load(text) or {}).get("model") or {}).get("init_args") or {}).get("selector")
        if isinstance(selector, dict | str) and (isinstance(selector, str) or "class_path" in selector):
            return
    for arg in args:
        arg = str(arg)
        if "selector" in arg and ("class_path" in arg or re.match(r"--model\.init_args\.selector(=|$)", arg)):
            return
    config["model.init_args.selector"] = None


class MissingInputError(FileNotFoundError):
    """A file or folder a run reads does not exist; the message names the key and how to make it."""


ROOT = Path(__file__).resolve().parents[1]


def _shown(path: Path) -> str:
    """``path`` relative to the working folder when under it (what a user would type), else absolute."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def pretraining_command(task: str | None) -> tuple[str, str | None]:
    """(the command that pretrains ``task``'s MV-MAE, the checkpoint it writes or None if unknown)."""
    config = ROOT / "configs" / "mae" / f"{task}.yaml"
    if task is None or not config.is_file():
        return "python cli.py fit --config configs/mae/<task>.yaml", None
    writes = None
    try:
        for cb in (yaml.safe_load(config.read_text()).get("trainer") or {}).get("callbacks") or []:
            init = cb.get("init_args") or {}
            if init.get("filename") == "last" and init.get("dirpath"):
                writes = f"{init['dirpath']}/last.ckpt"
    except (OSError, yaml.YAMLError, AttributeError):
        pass
    return f"python cli.py fit --config {_shown(config)}", writes


def check_inputs(config: Namespace) -> None:
    """Refuse, before any class is built, the two inputs a fresh clone lacks, with the command that
    makes each: the MV-MAE checkpoint a policy config names (``model.init_args.mae_ckpt``) and a
    data folder that does not exist when no task is set to collect it."""
    mae_ckpt = config.get("model.init_args.mae_ckpt")
    if isinstance(mae_ckpt, str | os.PathLike) and not Path(mae_ckpt).is_file():
        task = config.get("data.init_args.task")
        command, writes = pretraining_command(task)
        cpu = " --config configs/mae/cpu.yaml" if any(
            Path(os.fspath(c)).name == "cpu.yaml" for c in config.get("config") or []
        ) else ""
        elsewhere = f" (it writes {writes})" if writes and Path(writes) != Path(mae_ckpt) else ""
        raise MissingInputError(
            f"MV-MAE checkpoint {mae_ckpt} does not exist (model.init_args.mae_ckpt).\n"
            f"  pretrain it first:  {command}{cpu}{elsewhere}\n"
            "  or train a fresh MV-MAE with the policy:  --model.init_args.mae_ckpt=null"
        )
    data_dir, task = config.get("data.init_args.data_dir"), config.get("data.init_args.task")
    if isinstance(data_dir, str | os.PathLike) and task is None and not Path(data_dir).exists():
        from maeselect.sim import registry

        guess = Path(data_dir).name if Path(data_dir).name in registry.TASKS else "TASK"
        tasks = "" if guess != "TASK" else f"  (TASK: one of {', '.join(registry.TASKS)})"
        raise MissingInputError(
            f"data folder {data_dir} does not exist (data.init_args.data_dir) and no task is set to "
            "collect it.\n"
            f"  collect demonstrations:  python cli.py collect --task {guess} --episodes 50 --out {data_dir}"
            f"{tasks}\n"
            f"  or let the run collect them:  --data.init_args.task={guess}"
        )


def explicit_options(parser: LightningArgumentParser, args) -> set[str] | None:
    """The dotted keys the configs and the command line set (defaults left out), or None if unknown."""
    if isinstance(args, dict | Namespace):
        return None
    try:
        ns = parser.parse_args(args, defaults=False)
    except BaseException:  # jsonargparse exits on what it cannot parse without defaults: infer nothing
        return None
    sub = ns.get("subcommand")
    ns = ns.get(sub) if sub else ns
    return set(ns.as_flat().__dict__) if ns is not None else None


def infer_from_data(config: Namespace, explicit: set[str] | None) -> None:
    """Fill what the config leaves unset from the data, with one log line: ``data.cameras`` (null:
    every camera of the data), the policy's ``state_dim`` / ``action_dim`` and the MV-MAE's
    ``state_dim`` / ``num_views`` (each when no config or flag names it).

    With no data yet but ``data.task`` set, the values are the task's (what ``prepare_data`` will
    collect). A value the config does set is kept: the model then refuses data that disagrees (with
    a clear error in its ``setup``), as it refuses an MV-MAE checkpoint of other cameras.
    """
    import inspect
    import logging

    from maeselect.data.datamodule import ChunkDataModule
    from maeselect.data.reader import detect_format

    data, model = config.get("data"), config.get("model")
    if data is None or model is None or not data.get("class_path") or not model.get("class_path"):
        return
    try:
        if not issubclass(_import(data.class_path), ChunkDataModule):
            return
        params = inspect.signature(_import(model.class_path)).parameters
    except (ImportError, AttributeError, TypeError, ValueError):
        return
    init = data.init_args
    # config key -> (the name of the value in ChunkDataModule.inferred(), the parameter's default)
    wanted = {f"model.init_args.{k}": (k, params[k].default)
              for k in ("state_dim", "action_dim") if k in params}
    mae = model.init_args.get("mae") if "mae" in params else None
    if isinstance(mae, Namespace) and mae.get("class_path") and mae.get("init_args") is not None:
        try:
            mae_params = inspect.signature(_import(mae.class_path)).parameters
        except (ImportError, AttributeError, TypeError, ValueError):
            mae_params = {}
        wanted.update({f"model.init_args.mae.init_args.{k}": (src, mae_params[k].default) for k, src in
                       (("state_dim", "state_dim"), ("num_views", "num_cameras")) if k in mae_params})
    # Unset: named by no config or flag. When that cannot be told (explicit_options could not parse
    # without defaults), a value still at its default counts as unset: a value set otherwise is kept.
    wanted = {k: src for k, (src, default) in wanted.items()
              if (k not in explicit if explicit is not None else config.get(k) == default)}
    no_data = detect_format(init.data_dir) is None
    if (init.get("cameras") is not None and not wanted) or (no_data and init.get("task") is None):
        return  # nothing to infer, or no data and no task (the data module says so clearly)
    found = ChunkDataModule(**init.as_dict()).inferred()
    found["num_cameras"] = len(found["cameras"])
    said = [f"format {found['format']}"]
    if init.get("cameras") is None:
        init.cameras = found["cameras"]
        said.append(f"cameras {found['cameras']}")
        if "cameras" in params:
            model.init_args.cameras = found["cameras"]
    for key, src in wanted.items():
        config[key] = found[src]
        said.append(f"{key.replace('model.init_args.', '').replace('.init_args', '')} {found[src]}")
    if init.get("episodes") is None and found["episodes"] is not None:
        said.append(f"episodes {found['episodes']}")
    where = f"task {init.task} (no data yet in {init.data_dir})" if no_data else str(init.data_dir)
    logging.getLogger(__name__).info("inferred from %s: %s", where, ", ".join(said))


def _import(class_path: str):
    import importlib

    module, _, name = class_path.rpartition(".")
    return getattr(importlib.import_module(module), name)


class OutputDirError(OSError):
    """A folder a run writes into (checkpoints, logs, evaluation reports) cannot be written."""


def output_dirs(trainer: L.Trainer) -> list[tuple[str, str]]:
    """``(what, folder)`` for every folder the run will write into: the root dir, each logger's save dir,
    each checkpoint callback's ``dirpath`` and each evaluation callback's ``out_dir``."""
    dirs = [("trainer.default_root_dir", trainer.default_root_dir)]
    for logger in trainer.loggers:
        save_dir = getattr(logger, "save_dir", None)  # never .experiment: it would start the W&B run
        if save_dir:
            dirs.append((f"{type(logger).__name__} save_dir", save_dir))
    for cb in trainer.callbacks:
        for attr in ("dirpath", "out_dir"):
            value = getattr(cb, attr, None)
            if isinstance(value, str | os.PathLike):
                dirs.append((f"{type(cb).__name__} {attr}", value))
    return dirs


def check_output_dirs(trainer: L.Trainer) -> None:
    """Create every output folder of the run and prove it writable *before* training: otherwise the
    first checkpoint (after a whole epoch) or the first log line is where the run would fail."""
    for what, folder in output_dirs(trainer):
        path = os.fspath(folder)
        try:
            os.makedirs(path, exist_ok=True)
            probe = os.path.join(path, f".write_probe.{os.getpid()}")
            with open(probe, "wb"):
                pass
            os.remove(probe)
        except OSError as e:
            raise OutputDirError(
                f"{what} {path} is not a writable folder ({e.strerror or e}); the run writes its "
                "checkpoints, logs and evaluation reports there: choose another folder"
            ) from e


def trainer_defaults() -> dict:
    return {
        "logger": {
            "class_path": "lightning.pytorch.loggers.WandbLogger",
            "init_args": {"save_dir": "runs", "project": "maeselect", "offline": True},
        },
    }


SUBCOMMAND_HELP = {
    "fit": (
        "Train from a config (Lightning CLI): MV-MAE pretraining (configs/mae/<task>.yaml) or a policy\n"
        "(configs/<task>_<method>.yaml). Later --config files and --key=value flags override earlier\n"
        "ones; configs/cpu.yaml (configs/mae/cpu.yaml for pretraining) shrinks a run to a CPU.\n"
        "Checkpoints and W&B offline logs go under runs/; --ckpt_path last resumes a stopped run.",
        "examples:\n"
        "  python cli.py fit --config configs/mae/box_in_bin.yaml --config configs/mae/cpu.yaml\n"
        "  python cli.py fit --config configs/box_in_bin_mae_select.yaml --config configs/cpu.yaml \\\n"
        "      --model.init_args.mae_ckpt runs/mae/box_in_bin/last.ckpt",
    ),
    "validate": (
        "Compute the validation losses of a checkpoint on the data of its config (no training).\n"
        "Closed-loop success is measured by python cli.py eval.",
        "example:\n"
        "  python cli.py validate --config configs/box_in_bin_mae_select.yaml --ckpt_path runs/.../last.ckpt",
    ),
}
"""Lightning subcommand: (what it does, example), shown by ``python cli.py <subcommand> --help``."""


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, DefaultHelpFormatter):
    """jsonargparse's help with the description and examples kept as written."""


def build_cli(args: list[str] | None = None, run: bool = True, exit_on_error: bool = True) -> MAESelectCLI:
    """The project's Lightning CLI (subclass mode, data -> model links, W&B offline default logger,
    config.yaml overwritten); ``args`` as on the command line, ``run=False`` only instantiates.
    ``exit_on_error=False`` raises ``argparse.ArgumentError`` on a bad option (what :func:`main` uses)
    where jsonargparse would print its usage and exit."""
    cls = MAESelectCLI if exit_on_error else type("MAESelectCLI", (MAESelectCLI,), {"exit_on_error": False})
    return cls(
        L.LightningModule,
        L.LightningDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        trainer_defaults=trainer_defaults(),
        save_config_kwargs={"overwrite": True},
        parser_kwargs={
            # jsonargparse gives subcommand parsers the main parser's formatter: set it there.
            "formatter_class": _HelpFormatter,
            "prog": "python cli.py",
            **{name: {"description": what, "epilog": ex} for name, (what, ex) in SUBCOMMAND_HELP.items()},
        },
        args=args,
        run=run,
        auto_configure_optimizers=False,
    )


def _known_errors() -> tuple[type[BaseException], ...]:
    """maeselect's own bad-input errors: each message already names the file, key or option."""
    from maeselect.checkpoints import CheckpointError
    from maeselect.data.episodes import DatasetError, EpisodeError
    from maeselect.sim.base import TaskError
    from maeselect.sim.collect import CollectError

    return (MissingInputError, OutputDirError, CheckpointError, DatasetError, EpisodeError, TaskError,
            CollectError)


TRACEBACK_HINT = "(the whole traceback: MAESELECT_TRACEBACK=1 or --traceback)"


def _causes(error: BaseException):
    """``error`` and the exceptions it was raised from or during, outermost first."""
    seen: set[int] = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield error
        error = error.__cause__ or error.__context__


def _class_params(class_path: str) -> list[str]:
    import inspect

    try:
        params = inspect.signature(_import(class_path)).parameters.values()
    except (ImportError, AttributeError, TypeError, ValueError):
        return []
    return [p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _parser_options(parser) -> list[str]:
    """Every dotted option of a parser and of the classes it names: ``trainer.max_epochs``, ..."""
    keys = []
    for action in getattr(parser, "_actions", []):
        keys += [o[2:] for o in action.option_strings if o.startswith("--") and not o.endswith(".help")]
    return keys


def option_error(error: BaseException, command: str) -> list[str]:
    """A bad option as a few lines: the option, the closest valid ones (difflib), where to look.

    Reads jsonargparse's message: ``unrecognized arguments: --a.b`` and ``does not accept option
    'a.b'`` (a config file's key), or ``Option 'x' is not accepted`` inside a class's arguments
    (``model.init_args.x``, ``model.init_args.decoder.init_args.x``), whose valid names are that
    class's parameters. Anything else keeps jsonargparse's first lines.
    """
    import difflib

    message = str(error)
    args = [str(a) for a in getattr(error, "maeselect_args", [])]
    parsers = getattr(error, "maeselect_parsers", {})
    parser = parsers.get(command) or next(iter(parsers.values()), None)
    key, candidates = None, []
    if m := re.search(r"unrecognized arguments: (.*)", message):
        key = next((t[2:].split("=")[0] for t in m.group(1).split() if t.startswith("--")), None)
    elif m := re.search(r"does not accept option '([^']+)'", message):
        key = m.group(1)
    elif m := re.search(r"Option '([^']+)' is not accepted", message):
        groups = re.findall(r'Parser key "([^"]+)"', message)
        nested = re.search(r"NestedArg\(key='([^']+)'", message)
        if groups and nested:
            key = f"{groups[0]}.init_args.{nested.group(1)}"
        elif groups:
            key = ".init_args.".join(groups) + f".init_args.{m.group(1)}"
        classes = re.findall(r"class_path[=\s]'([\w.]+)'", message)
        if key and classes:
            scope = key.rsplit(".", 1)[0]
            candidates = [f"{scope}.{p}" for p in _class_params(classes[-1])]
    if key is None:
        lines = [ln for ln in message.splitlines() if ln.strip() and not ln.lstrip().startswith("Given")]
        return [f"{command}: error: {lines[0].strip() if lines else message}", *lines[1:5], TRACEBACK_HINT]
    if not candidates and parser is not None:
        candidates = _parser_options(parser)
    where = "" if any(a.lstrip("-").split("=")[0] == key for a in args) else " (in a --config file)"
    # First the options of the same group (a typo in the last part: max_epohcs), compared by that
    # part alone: the shared prefix would make every option of the group look close.
    scope, _, last = key.rpartition(".")
    names = {c.rpartition(".")[2]: c for c in candidates if c.rpartition(".")[0] == scope}
    close = [names[n] for n in difflib.get_close_matches(last, list(names), n=3, cutoff=0.6)]
    if not close:  # a typo in the group's name (--trainr.max_epochs)
        close = difflib.get_close_matches(key, candidates, n=3, cutoff=0.6)
    lines = [f"{command}: error: unknown option {key}{where}"]
    if close:
        lines.append("  did you mean: " + ", ".join(f"--{c}" for c in close) + "?")
    lines.append(f"  every option: python cli.py {command} --help   {TRACEBACK_HINT}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the Lightning CLI. A bad option, a missing input and maeselect's own bad-input errors end
    in a few lines to stderr (exit 1; 2 for a bad option); ``MAESELECT_TRACEBACK=1`` raises instead."""
    command = (argv or sys.argv[1:] or ["fit"])[0]
    if os.environ.get("MAESELECT_TRACEBACK") == "1":
        build_cli(None if argv is None or argv == sys.argv[1:] else argv)
        return 0
    try:
        build_cli(None if argv is None or argv == sys.argv[1:] else argv, exit_on_error=False)
    except argparse.ArgumentError as e:
        print("\n".join(option_error(e, command)), file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001
        # jsonargparse wraps what a class raised while being built (ValueError: "Does not validate
        # against any of the Union subtypes"); the error that says what is wrong is in the chain.
        known = _known_errors()
        cause = next((c for c in _causes(e) if isinstance(c, known)), None)
        if cause is None:
            cause = next((c for c in _causes(e) if isinstance(c, FileNotFoundError)), None)
        if cause is None:
            raise
        print(f"{command}: error: {cause}", file=sys.stderr)
        return 1
    return 0
