"""Property-based tests of the HDF5 reader and the batch contract: any episode files give either a
correct batch or a DatasetError that names every bad file; never a crash or a wrongly shaped batch."""

from __future__ import annotations

import tempfile
from pathlib import Path

import h5py
import numpy as np
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from maeselect.contract import ChunkBatch
from maeselect.data import ChunkDataModule, DatasetError

CAMERAS = ["top", "left"]
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def episode_specs(draw, state_dim: int, action_dim: int):
    """One episode file's content, sometimes broken in one or more ways."""
    length = draw(st.integers(0, 10))
    broken = draw(st.integers(0, 3)) == 0  # a quarter of the files broken: valid datasets stay common
    spec = {
        "length": length,
        "qpos_shape": (length, state_dim),
        "qpos_dtype": "float32",
        "action_len": length,
        "action_dim": action_dim,
        "action_dtype": "float32",
        "cameras": ["top", "left", "front"],
        "image": {"top": ((16, 20, 3), "uint8"), "left": ((12, 12, 3), "uint8")},
        "nan": None,
        "missing": None,
    }
    if broken:
        kinds = ["qpos_shape", "dtype", "action_len", "camera", "image", "nan", "missing"]
        kind = draw(st.sampled_from(kinds))
        if kind == "qpos_shape":
            spec["qpos_shape"] = draw(st.sampled_from([(length,), (length, 0), (length, state_dim, 1)]))
        elif kind == "dtype":
            key = draw(st.sampled_from(["qpos_dtype", "action_dtype"]))
            spec[key] = draw(st.sampled_from(["bool", "int16"]))
        elif kind == "action_len":
            spec["action_len"] = length + draw(st.sampled_from([-1, 1]))
        elif kind == "camera":
            spec["cameras"] = draw(st.sampled_from([["top"], ["left", "front"], []]))
        elif kind == "image":
            shape = draw(st.sampled_from([(16, 16, 1), (16, 16, 4), (16, 16), (0, 16, 3), (16, 16, 3)]))
            spec["image"]["left"] = (shape, draw(st.sampled_from(["uint8", "float32", "uint16"])))
        elif kind == "nan" and length:
            spec["nan"] = (draw(st.sampled_from(["qpos", "action"])), draw(st.integers(0, length - 1)),
                           draw(st.sampled_from([np.nan, np.inf, -np.inf])))
        elif kind == "missing":
            spec["missing"] = draw(st.sampled_from(["observations/qpos", "action", "observations/images"]))
    return spec


def write(path: Path, spec: dict, rng: np.random.Generator) -> np.ndarray | None:
    """Write ``spec``; return the qpos as stored (or None when missing)."""
    n = spec["length"]
    qpos = rng.normal(size=spec["qpos_shape"]).astype(spec["qpos_dtype"])
    action = rng.normal(size=(spec["action_len"], spec["action_dim"])).astype(spec["action_dtype"])
    if spec["nan"] is not None:
        key, t, value = spec["nan"]
        (qpos if key == "qpos" else action).reshape(n, -1)[t, 0] = value
    with h5py.File(path, "w") as f:
        if spec["missing"] != "observations/qpos":
            f["observations/qpos"] = qpos
        if spec["missing"] != "action":
            f["action"] = action
        if spec["missing"] != "observations/images":
            group = f.require_group("observations/images")
            for cam in spec["cameras"]:
                shape, dtype = spec["image"].get(cam, ((8, 8, 3), "uint8"))
                group[cam] = rng.integers(0, 256, size=(n, *shape)).astype(dtype)
    return qpos if spec["missing"] != "observations/qpos" else None


def is_valid(spec: dict, min_length: int) -> bool:
    """The oracle: what the reader must accept."""
    if spec["missing"] is not None or not set(CAMERAS) <= set(spec["cameras"]):
        return False
    if len(spec["qpos_shape"]) != 2 or spec["qpos_shape"][1] == 0:
        return False
    if spec["qpos_dtype"] == "bool" or spec["action_dtype"] == "bool":
        return False
    for cam in CAMERAS:
        shape, dtype = spec["image"][cam]
        if len(shape) != 3 or shape[-1] != 3 or dtype != "uint8" or 0 in shape[:2]:
            return False
    if spec["action_len"] != spec["length"] or spec["length"] < min_length:
        return False
    return spec["nan"] is None


@SETTINGS
@given(
    data=st.data(),
    dims=st.tuples(st.integers(1, 3), st.integers(1, 3)),
    n_episodes=st.integers(1, 3),
    chunk_size=st.integers(1, 3),
    crop_size=st.sampled_from([None, 6]),
    pairs=st.booleans(),
    cache=st.sampled_from(["ram", "none"]),
    seed=st.integers(0, 2**16),
)
def test_any_episode_files_give_a_correct_batch_or_a_clear_error(
    data, dims, n_episodes, chunk_size, crop_size, pairs, cache, seed
):
    specs = [data.draw(episode_specs(*dims)) for _ in range(n_episodes)]
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"episode_{i:06d}.hdf5" for i in range(n_episodes)]
        qpos = [write(p, s, rng) for p, s in zip(paths, specs, strict=True)]
        valid = [is_valid(s, 2 * chunk_size) for s in specs]
        dm = ChunkDataModule(tmp, CAMERAS, chunk_size=chunk_size, image_size=8, crop_size=crop_size,
                             batch_size=4, num_workers=0, val_fraction=0.0, pairs=pairs, cache=cache)
        event("bad input" if not all(valid) else "valid input")
        if not all(valid):
            try:
                dm.prepare_data()
                dm.setup("fit")
            except DatasetError as e:
                for path, ok in zip(paths, valid, strict=True):
                    assert (str(path) in str(e)) != ok, f"{path.name} (valid={ok}) misreported: {e}"
                return
            raise AssertionError(f"bad episodes accepted: {specs}")
        dm.prepare_data()
        dm.setup("fit")
        side = crop_size or 8
        seen = 0
        for batch in dm.train_dataloader():
            b = len(batch["t"])
            expected_keys = {k for k in ChunkBatch.__annotations__ if pairs or not k.startswith("next_")}
            assert set(batch) == expected_keys
            for prefix in ("", "next_") if pairs else ("",):
                assert batch[f"{prefix}images"].shape == (b, 2, 3, side, side)
                assert batch[f"{prefix}images"].dtype == torch.uint8
                assert batch[f"{prefix}qpos"].shape == (b, dims[0])
                assert batch[f"{prefix}qpos"].dtype == torch.float32
                assert batch[f"{prefix}actions"].shape == (b, chunk_size, dims[1])
                assert batch[f"{prefix}actions"].dtype == torch.float32
                assert batch[f"{prefix}is_pad"].shape == (b, chunk_size)
            for e, t, q in zip(batch["episode"], batch["t"], batch["qpos"], strict=True):
                np.testing.assert_array_equal(q.numpy(), qpos[int(e)][int(t)].astype(np.float32))
            seen += b
        assert seen == sum(s["length"] - (chunk_size if pairs else 0) for s in specs)


@SETTINGS
@given(
    n_views=st.integers(1, 3),
    stored=st.lists(st.tuples(st.integers(3, 40), st.integers(3, 40)), min_size=3, max_size=3),
    image_size=st.integers(4, 16),
    crop=st.integers(1, 4),
    square_crop=st.booleans(),
    chunk_size=st.integers(1, 4),
    extra=st.lists(st.integers(0, 5), min_size=1, max_size=3),
    pairs=st.booleans(),
)
def test_cache_and_disk_reads_agree_for_any_shapes(
    n_views, stored, image_size, crop, square_crop, chunk_size, extra, pairs
):
    """Any camera count, stored frame shape (any aspect ratio), size, crop and chunk: the RAM cache and
    per-sample reading give identical samples of the contracted shapes."""
    cameras = ["a", "b", "c"][:n_views]
    crop_size = max(1, image_size - crop + 1)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        for i, more in enumerate(extra):
            n = 2 * chunk_size + more
            with h5py.File(Path(tmp) / f"episode_{i:06d}.hdf5", "w") as f:
                f["observations/qpos"] = rng.normal(size=(n, 2)).astype(np.float32)
                f["action"] = rng.normal(size=(n, 3)).astype(np.float32)
                for cam, (h, w) in zip(cameras, stored, strict=False):
                    f[f"observations/images/{cam}"] = rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8)
        sets = {}
        for cache in ("ram", "none"):
            dm = ChunkDataModule(tmp, cameras, chunk_size=chunk_size, image_size=image_size,
                                 crop_size=crop_size, num_workers=0, val_fraction=0.0, pairs=pairs,
                                 cache=cache, random_crop=False, square_crop=square_crop)
            dm.prepare_data()
            dm.setup("fit")
            sets[cache] = [dm.train_set[i] for i in range(len(dm.train_set))]
        assert len(sets["ram"]) == sum(2 * chunk_size + m - (chunk_size if pairs else 0) for m in extra)
        for a, b in zip(sets["ram"], sets["none"], strict=True):
            assert a.keys() == b.keys()
            assert a["images"].shape == (n_views, 3, crop_size, crop_size)
            assert a["images"].dtype == torch.uint8
            assert a["actions"].shape == (chunk_size, 3) and a["is_pad"].shape == (chunk_size,)
            for k in a:
                assert torch.equal(a[k], b[k]), k
