"""The Lightning DataModule over a directory of demonstrations: ACT-layout HDF5 episodes or a LeRobot
v3.0 dataset (``format``; :mod:`maeselect.data.reader` says how a format plugs in).

Lifecycle:

- :meth:`ChunkDataModule.prepare_data` (once, rank 0): when ``data_dir`` is missing, holds no
  ``*.hdf5``, fewer than ``episodes`` or an interrupted collection, and ``task`` is set, runs the
  scripted expert through ``maeselect.sim.collect`` (which extends a shorter collection); then
  validates every episode (:func:`maeselect.data.episodes.scan_episodes`).
- Unset ``cameras`` are read from the data (every camera of the dataset, sorted); the state and action
  dimensions and the episode count always are, and :meth:`ChunkDataModule.inferred` reports them
  (one log line says what was inferred).
- :meth:`ChunkDataModule.setup` (every rank): validates (once per process), keeps the first
  ``episodes`` usable episodes (by file name; all with ``episodes: null``), splits them by episode
  with ``split_seed``, computes or reads ``stats.json`` over the training episodes, fills
  ``.stats`` and ``.spec``, and loads the RAM cache when ``cache`` asks for it.

Batches follow :class:`maeselect.contract.ChunkBatch`: images uint8 (B, V, 3, H, W) in the order of
``cameras``, cropped to ``crop_size`` (random crop in training unless ``random_crop`` is off, centre
crop in validation), qpos and actions float32 in physical units (the model normalises them).

Training order and resumption: the training loader shuffles with
:class:`~maeselect.data.sampler.EpochShuffleSampler` (order and random crops a function of the seed and
the epoch; the seed is ``seed_everything``'s), and :meth:`ChunkDataModule.state_dict` puts the
sampler's epoch, the seed and the global torch / numpy / python (and CUDA) RNG states into every
checkpoint. Resuming a fit from a checkpoint saved at the end of an epoch (``ModelCheckpoint``'s
default) therefore continues with the batches, crops and model-side random draws (views, noise,
masks, dropout) that the uninterrupted run would have used.

Caching (``cache``): ``ram`` decodes, fits (resize / square crop) and keeps every episode's frames as
uint8 in memory, once in ``setup`` in the main process, so forked DataLoader workers share the pages
(video is decoded once, here); ``none`` reads and fits frames per sample (for video: a seek and a
decode per sample, slow); ``auto`` picks ``ram`` when the fitted frames of all episodes fit in
``ram_budget_gb``.
"""

from __future__ import annotations

import logging
import os
import random
import warnings
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader

from maeselect.data.dataset import ChunkPairDataset, load_episode_images
from maeselect.data.reader import (
    FORMAT_CHOICES,
    DatasetError,
    EpisodeInfo,
    EpisodeReader,
    detect_format,
    open_reader,
    scan_episodes,
)
from maeselect.data.sampler import EpochShuffleSampler, FixedOrderSampler
from maeselect.data.stats import load_or_compute_stats

log = logging.getLogger(__name__)

CACHE_MODES = ("auto", "ram", "none")
DEFAULT_FPS = 50
DEFAULT_EPISODES = 50
"""Episodes generated into an empty ``data_dir`` when ``episodes`` is ``None``."""


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Split episode indices ``0..n-1`` into (train, val), both sorted, by a seeded permutation.

    Validation gets ``max(1, round(val_fraction * n))`` episodes (at most ``n - 1``) when ``n >= 2``
    and ``val_fraction > 0``; otherwise none.
    """
    if n < 2 or val_fraction <= 0:
        return list(range(n)), []
    n_val = min(n - 1, max(1, round(val_fraction * n)))
    perm = np.random.default_rng(seed).permutation(n)
    return sorted(int(i) for i in perm[n_val:]), sorted(int(i) for i in perm[:n_val])


def _valid_tasks() -> list[str]:
    try:
        from maeselect.sim.registry import TASKS

        return sorted(TASKS)
    except Exception:  # the error message must not fail because the sim side does not import
        return []


class ChunkDataModule(pl.LightningDataModule):
    """Consecutive chunk pairs ``(D_t, D_{t+T})`` from a directory of demonstrations.

    Args:
        data_dir: directory of ``*.hdf5`` episodes (sorted by name = episode index), or the root of a
            LeRobot v3.0 dataset (the folder holding ``meta/info.json``).
        cameras: the camera set V, in view-index order (names of ``/observations/images/<camera>``
            in HDF5, ``observation.images.<camera>`` in LeRobot); ``None``: every camera of the data.
        chunk_size: T; episodes shorter than 2T steps are bad input.
        image_size: side the stored frames are fitted to (resize, see ``square_crop``).
        crop_size: side of the crop applied after fitting; ``None`` keeps ``image_size``.
        batch_size: samples a batch.
        num_workers: DataLoader worker processes (persistent when > 0).
        val_fraction: fraction of episodes held out for validation, in [0, 1); 0 = no val loader.
        split_seed: seed of the episode split.
        pairs: also yield the chunk at t + T (MAE-Select); fixed-view baselines need only D_t.
        task: task id to generate the data from when ``data_dir`` is missing or empty.
        episodes: the demonstrations used: the first ``episodes`` usable episodes of ``data_dir``
            by file name (a warning says so when the folder holds more); ``None`` uses all. Fewer
            present is an error without ``task``; with ``task`` the missing ones are generated
            (``None``: :data:`DEFAULT_EPISODES` into an empty folder).
        collect_seed: first seed of the generated episodes.
        collect_workers: processes ``collect`` renders with.
        cache: ``auto`` | ``ram`` | ``none`` (see module docstring).
        ram_budget_gb: RAM the ``auto`` cache may use.
        skip_bad_episodes: skip unusable episodes with a warning instead of failing.
        random_crop: random crop in training (off: centre crop in training too).
        square_crop: centre-crop non-square frames to a square before resizing (keeps the aspect
            ratio); off, the whole frame is squeezed to a square.
        format: ``auto`` (LeRobot when ``data_dir/meta/info.json`` exists, else ACT HDF5),
            ``act_hdf5`` or ``lerobot``.
    """

    def __init__(
        self,
        data_dir: str,
        cameras: list[str] | None = None,
        chunk_size: int = 100,
        image_size: int = 96,
        crop_size: int | None = None,
        batch_size: int = 32,
        num_workers: int = 2,
        val_fraction: float = 0.1,
        split_seed: int = 0,
        pairs: bool = True,
        task: str | None = None,
        episodes: int | None = None,
        collect_seed: int = 0,
        collect_workers: int = 2,
        cache: str = "auto",
        ram_budget_gb: float = 4.0,
        skip_bad_episodes: bool = False,
        random_crop: bool = True,
        square_crop: bool = True,
        format: str = "auto",
    ):
        super().__init__()
        if isinstance(cameras, str):
            cameras = [c for c in cameras.split(",") if c]
        if cameras is not None:
            cameras = list(cameras)
            if not cameras or not all(isinstance(c, str) and c for c in cameras):
                raise ValueError(f"cameras must be a non-empty list of camera names or null (all the data's "
                                 f"cameras); got {cameras!r}")
            if len(set(cameras)) != len(cameras):
                raise ValueError(f"cameras {cameras} name a camera twice")
        for name, value, low in (("chunk_size", chunk_size, 1), ("image_size", image_size, 1),
                                 ("batch_size", batch_size, 1), ("num_workers", num_workers, 0),
                                 ("episodes", episodes, 1), ("collect_workers", collect_workers, 1)):
            if name == "episodes" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
        if crop_size is not None and not (isinstance(crop_size, int) and 1 <= crop_size <= image_size):
            raise ValueError(
                f"crop_size must be None or an integer in [1, image_size={image_size}]; got {crop_size!r}"
            )
        if not 0 <= val_fraction < 1:
            raise ValueError(f"val_fraction must be in [0, 1); got {val_fraction!r}")
        if cache not in CACHE_MODES:
            raise ValueError(f"cache {cache!r} is not one of {CACHE_MODES}")
        if format not in FORMAT_CHOICES:
            raise ValueError(f"data.format {format!r} is not one of {list(FORMAT_CHOICES)}")
        if ram_budget_gb < 0:
            raise ValueError(f"ram_budget_gb must be >= 0; got {ram_budget_gb!r}")
        self.save_hyperparameters(logger=False)
        self.data_dir = Path(data_dir)
        self.cameras = list(cameras) if cameras is not None else None
        self.format = format
        self.chunk_size = chunk_size
        self.image_size = image_size
        self.crop_size = crop_size
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.val_fraction = val_fraction
        self.split_seed = split_seed
        self.pairs = pairs
        self.task = task
        self.episodes = episodes
        self.collect_seed = collect_seed
        self.collect_workers = collect_workers
        self.cache = cache
        self.ram_budget_gb = ram_budget_gb
        self.skip_bad_episodes = skip_bad_episodes
        self.random_crop = random_crop
        self.square_crop = square_crop

        self.episode_infos: list[EpisodeInfo] | None = None
        """Validated episodes (sorted by file name); the ``episode`` field of a batch indexes this list."""
        self.train_ids: list[int] = []
        self.val_ids: list[int] = []
        self.stats: dict | None = None
        self.spec: dict | None = None
        self.cache_mode: str | None = None
        """``ram`` or ``none``: what ``cache`` resolved to in :meth:`setup`."""
        self.train_set: ChunkPairDataset | None = None
        self.val_set: ChunkPairDataset | None = None
        self._images: dict[int, np.ndarray] = {}
        self._reader_obj: EpisodeReader | None = None
        self._inferred_logged = False
        self._sampler: EpochShuffleSampler | None = None
        self._seed: int | None = None
        self._epoch = 0
        """The training sampler's next epoch (restored from a checkpoint by :meth:`load_state_dict`)."""

    # -- Lightning hooks ------------------------------------------------------------------------
    def prepare_data(self) -> None:
        """Generate the episodes with the scripted expert when needed, then validate them.

        Collection runs when ``task`` is set and ``data_dir`` is missing, holds no ``*.hdf5``, holds
        fewer than ``episodes``, or holds a collection that was interrupted (``meta.json`` has
        ``complete: false``; ``collect`` resumes or extends it). Without ``task`` a missing or empty
        directory is an error.
        """
        reason = self._collection_needed()
        if reason is not None and self._format() != "act_hdf5":
            reason = None  # collect writes ACT HDF5 only; a LeRobot folder is read as it is
        if reason == "interrupted" and self.task is None:
            warnings.warn(f"{self.data_dir / 'meta.json'} says its collection was interrupted; training on "
                          "the episodes present (set task to finish collecting)", stacklevel=2)
        elif reason is not None:
            if self.task is None:
                raise DatasetError(self._no_data_message())
            # Imported here: the sim side (MuJoCo, rendering) is only needed to generate data.
            from maeselect.sim.collect import collect

            wanted = self.episodes if self.episodes is not None else DEFAULT_EPISODES
            log.info("generating %d %s episodes into %s", wanted, self.task, self.data_dir)
            collect(
                self.task,
                self.data_dir,
                wanted,
                cameras=self.cameras,  # None: the task's own cameras
                image_size=self.image_size,
                seed=self.collect_seed,
                workers=self.collect_workers,
            )
        self._scan()

    def setup(self, stage: str | None = None) -> None:
        """Validate, split, compute statistics and spec, and build the datasets (idempotent)."""
        if self.train_set is not None:
            return
        infos = self._scan()
        meta = self._reader().meta()
        if self.task is not None and meta.get("task") not in (None, self.task):
            raise DatasetError(
                f"{self.data_dir / 'meta.json'} says the episodes are of task {meta['task']!r}, but the data "
                f"module is configured with task {self.task!r}; point data_dir elsewhere or fix task"
            )
        stored = meta.get("image_size")
        if stored is not None and int(stored) < self.image_size:
            # Upscaled frames would look sharp-edged and blurry at once: a run configured for 240 px must not
            # silently train on a 72 px collection that happens to share its data_dir.
            raise DatasetError(
                f"{self.data_dir / 'meta.json'} says the frames were rendered at {stored} px, smaller than "
                f"data.image_size = {self.image_size}; collect at that size into another data_dir "
                f"(python cli.py collect ... --image-size {self.image_size}) or lower image_size"
            )
        self.train_ids, self.val_ids = split_episodes(len(infos), self.val_fraction, self.split_seed)
        if self.val_fraction > 0 and not self.val_ids:
            warnings.warn(f"only {len(infos)} episode in {self.data_dir}: no validation split", stacklevel=2)
        train = [infos[i] for i in self.train_ids]
        self.stats = load_or_compute_stats(self.data_dir, train, self.cameras)
        self._log_inferred(infos)
        task = meta.get("task", self.task)
        if task is None:
            task = infos[0].attrs.get("task")
        self.spec = {
            "task": task,
            "cameras": list(self.cameras),
            "chunk_size": self.chunk_size,
            "image_size": self.image_size,
            "crop_size": self.crop_size if self.crop_size is not None else self.image_size,
            "state_dim": infos[0].state_dim,
            "action_dim": infos[0].action_dim,
            "fps": int(meta.get("fps", DEFAULT_FPS)),
        }
        self.cache_mode = self._resolve_cache(infos)
        if self.cache_mode == "ram":
            self._load_cache(infos)
        common = dict(reader=self._reader(), cameras=self.cameras, chunk_size=self.chunk_size,
                      image_size=self.image_size, crop_size=self.crop_size, pairs=self.pairs,
                      square_crop=self.square_crop, images=self._images)
        self.train_set = ChunkPairDataset(train, self.train_ids, random_crop=self.random_crop, **common)
        if self.val_ids:
            self.val_set = ChunkPairDataset([infos[i] for i in self.val_ids], self.val_ids,
                                            random_crop=False, **common)

    def train_dataloader(self) -> DataLoader:
        self._require_setup()
        if self._seed is None:
            seed = os.environ.get("PL_GLOBAL_SEED")  # set by seed_everything (the CLI's seed_everything)
            self._seed = int(seed) if seed is not None else int(torch.randint(0, 2**31 - 1, ()).item())
        if self._sampler is not None:
            self._epoch = self._sampler.epoch  # a reloaded loader goes on where the last one stopped
        self._sampler = EpochShuffleSampler(self.train_set, self._seed, self._epoch, *self._world_rank())
        # Worker seeds come from this generator, not the global RNG: persistent workers draw them once, a
        # resumed run once more, and a draw from the global RNG would shift the model's random stream.
        # (The samples' crops come from the sampler's seeds, so the workers' own RNG is never used.)
        generator = torch.Generator().manual_seed(self._seed)
        return self._loader(self.train_set, shuffle=False, sampler=self._sampler, generator=generator)

    def state_dict(self) -> dict:
        """What a resumed fit needs to draw the same batches and random numbers (saved in checkpoints)."""
        epoch = self._sampler.epoch if self._sampler is not None else self._epoch
        return {"train_epoch": epoch, "seed": self._seed, "rng": _rng_states()}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore :meth:`state_dict` when resuming a fit (a validate or test run keeps its own RNG)."""
        self._epoch = int(state_dict.get("train_epoch", 0))
        self._sampler = None
        if state_dict.get("seed") is not None:
            self._seed = int(state_dict["seed"])
        trainer = self._trainer_or_none()
        fitting = trainer is not None and getattr(trainer.state.fn, "value", None) == "fit"
        if fitting and state_dict.get("rng"):
            _set_rng_states(state_dict["rng"])

    def _trainer_or_none(self):
        try:
            return self.trainer
        except RuntimeError:
            return None

    def val_dataloader(self) -> DataLoader | list:
        """The validation loader, or ``[]`` (Lightning then skips validation) when there is no split."""
        self._require_setup()
        if self.val_set is None:
            return []
        # A private generator for the worker seeds (centre crops need none): a draw from the global RNG
        # would happen once with persistent workers and every epoch without, changing the model's stream.
        return self._loader(
            self.val_set,
            shuffle=False,
            sampler=FixedOrderSampler(self.val_set, *self._world_rank()),
            generator=torch.Generator().manual_seed(0),
        )

    def teardown(self, stage: str | None = None) -> None:
        for ds in (self.train_set, self.val_set):
            if ds is not None:
                ds.close()

    # -- helpers --------------------------------------------------------------------------------
    @property
    def episode_paths(self) -> list[Path]:
        """Paths of the files holding the validated episodes (index = the batch's ``episode`` field;
        in a LeRobot dataset many episodes share one file: see ``episode_infos[i].name``)."""
        return [e.path for e in self.episode_infos or []]

    def inferred(self) -> dict:
        """What the data says, for the options a config may leave unset: ``cameras`` (all of them
        when ``cameras`` is None), ``state_dim``, ``action_dim``, ``episodes``, ``format``, ``fps``.

        Reads one episode's arrays (HDF5) or the metadata (LeRobot); no full validation, so it is
        cheap enough to call before the model is built (:mod:`maeselect.train` does). With no data
        yet and ``task`` set, the answers are the task's: what :meth:`prepare_data` will collect.
        """
        if detect_format(self.data_dir) is None and self.task is not None:
            from maeselect.sim.registry import task_class

            cls = task_class(self.task)
            cameras = self.cameras if self.cameras is not None else list(cls.default_cameras)
            return {"format": "act_hdf5 (to collect)", "cameras": list(cameras),
                    "state_dim": int(cls.state_dim), "action_dim": int(cls.action_dim),
                    "episodes": self.episodes, "fps": int(cls.fps)}
        reader = self._reader()
        cameras = self.cameras if self.cameras is not None else self._all_cameras()
        names = reader.list_episodes()
        if not names:
            raise DatasetError(self._no_data_message())
        first = reader.read_episode(names[0], cameras, min_length=1)
        episodes = self.episodes if self.episodes is not None else len(names)
        return {"format": reader.format, "cameras": list(cameras), "state_dim": first.state_dim,
                "action_dim": first.action_dim, "episodes": episodes,
                "fps": int(reader.meta().get("fps", DEFAULT_FPS))}

    def _format(self) -> str:
        return self.format if self.format != "auto" else (detect_format(self.data_dir) or "act_hdf5")

    def _reader(self) -> EpisodeReader:
        if self._reader_obj is None:
            self._reader_obj = open_reader(self.data_dir, self._format())
        return self._reader_obj

    def _all_cameras(self) -> list[str]:
        cameras = self._reader().cameras()
        if not cameras:
            raise DatasetError(
                f"data.cameras is null and {self.data_dir} offers no camera to read; name the cameras "
                f"(expected {self._reader().layout})"
            )
        return cameras

    def _log_inferred(self, infos: list[EpisodeInfo]) -> None:
        if self._inferred_logged or self.hparams.get("cameras") is not None:
            return  # nothing the data module inferred itself (the CLI logs what it inferred for the model)
        self._inferred_logged = True
        said = [f"format {self._reader().format}", f"cameras {self.cameras}"]
        said += [f"state_dim {infos[0].state_dim}", f"action_dim {infos[0].action_dim}"]
        if self.episodes is None:
            said.append(f"episodes {len(infos)}")
        log.info("inferred from %s: %s", self.data_dir, ", ".join(said))

    def _world_rank(self) -> tuple[int, int]:
        """The DDP world size and this process's rank (1 and 0 outside a trainer)."""
        trainer = self._trainer_or_none()
        return (trainer.world_size, trainer.global_rank) if trainer is not None else (1, 0)

    def _loader(self, dataset: ChunkPairDataset, shuffle: bool, **kwargs) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=torch.cuda.is_available(),
            **kwargs,
        )

    def _collection_needed(self) -> str | None:
        if not self.data_dir.is_dir():
            return "missing"
        reader = self._reader()
        present = len(reader.list_episodes())
        if not present:
            return "empty"
        if reader.meta().get("complete") is False:
            return "interrupted"
        wanted = self.episodes
        if self.task is not None and wanted is not None and present < wanted:
            return "short"
        return None

    def _scan(self) -> list[EpisodeInfo]:
        if self.episode_infos is None:
            if not self.data_dir.is_dir():
                raise DatasetError(self._no_data_message())
            if self._reader_obj is not None and self._reader_obj.format != self._format():
                self._reader_obj = None  # collect just wrote into a folder that was missing
            if self.cameras is None:
                self.cameras = self._all_cameras()
            infos = scan_episodes(
                self._reader(), self.cameras, 2 * self.chunk_size, skip_bad=self.skip_bad_episodes,
                progress=True,
            )
            self.episode_infos = self._first_episodes(infos)
        return self.episode_infos

    def _first_episodes(self, infos: list[EpisodeInfo]) -> list[EpisodeInfo]:
        """The first ``episodes`` of ``infos`` (all with ``None``); fewer is bad input."""
        if self.episodes is None or len(infos) == self.episodes:
            return infos
        if len(infos) < self.episodes:
            usable = " usable" if self.skip_bad_episodes else ""
            fix = ("set data.init_args.task to generate the rest" if self.task is None else
                   "rerun so prepare_data() collects the rest, or point data_dir at a complete collection")
            raise DatasetError(
                f"data_dir {self.data_dir} holds {len(infos)}{usable} episode(s) but "
                f"data.init_args.episodes = {self.episodes}; lower episodes (null uses all), {fix}"
            )
        warnings.warn(
            f"{self.data_dir} holds {len(infos)} episodes; training on the first {self.episodes} by file "
            f"name (data.init_args.episodes = {self.episodes}; null uses all of them)", stacklevel=3,
        )
        return infos[: self.episodes]

    def _no_data_message(self) -> str:
        state = "does not exist" if not self.data_dir.exists() else "contains no *.hdf5 episode files"
        if self.data_dir.exists() and self._format() == "lerobot":
            state = "is a LeRobot dataset without episodes"
        tasks = _valid_tasks()
        hint = f" (one of {tasks})" if tasks else ""
        return (
            f"data_dir {self.data_dir} {state} and no task is configured to generate it: point data_dir at a "
            f"directory of ACT-layout episode_*.hdf5 files or a LeRobot v3.0 dataset (meta/info.json), "
            f"or set task{hint} so prepare_data() "
            "records scripted demonstrations there"
        )

    def _require_setup(self) -> None:
        if self.train_set is None:
            raise RuntimeError("call setup() before asking for a dataloader (Lightning's Trainer does this)")

    def _resolve_cache(self, infos: list[EpisodeInfo]) -> str:
        if self.cache != "auto":
            return self.cache
        need = sum(e.length for e in infos) * len(self.cameras) * 3 * self.image_size**2
        fits = need <= self.ram_budget_gb * 2**30
        log.info("cache auto: fitted frames need %.2f GB, budget %.2f GB -> %s",
                 need / 2**30, self.ram_budget_gb, "ram" if fits else "none")
        return "ram" if fits else "none"

    def _load_cache(self, infos: list[EpisodeInfo]) -> None:
        from tqdm import tqdm

        reader = self._reader()
        try:
            for i, info in enumerate(tqdm(infos, desc="caching episodes", unit="episode", leave=False)):
                if i not in self._images:
                    self._images[i] = load_episode_images(info, self.cameras, self.image_size,
                                                          self.square_crop, reader)
        finally:
            reader.close()  # handles must not be inherited by forked workers


def _rng_states() -> dict:
    """The global RNG states of this process, as tensors and plain Python values (``weights_only``-safe)."""
    np_state = np.random.get_state()
    states = {
        "torch": torch.get_rng_state(),
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]],
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def _set_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    name, keys, *rest = states["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), *rest))
    version, internal, gauss = states["python"]
    random.setstate((version, tuple(internal), gauss))
    cuda = states.get("cuda")
    if cuda and torch.cuda.is_available():
        # A run resumed on fewer GPUs restores the generators it has.
        for i, state in enumerate(cuda[: torch.cuda.device_count()]):
            torch.cuda.set_rng_state(state, i)
