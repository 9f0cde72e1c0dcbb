"""Where a result came from: digests of files, weights, settings and demonstrations, the MV-MAE's
record (exported to and installed from another machine), and the checks that tell a stored row
that no longer belongs with the task's others (other settings, demonstrations or MV-MAE).

Pretraining and collection are not bitwise repeatable across machines, so a row records the digests
of what it was trained on, and a table compares only rows that agree on them.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

from bench.jsonio import atomic_json
from bench.rows import decoder_of


def torch_load(ckpt: Path) -> dict:
    import torch

    return torch.load(ckpt, map_location="cpu", weights_only=False)


def file_sha256(path: Path) -> str:
    """The first 16 hex digits of a file's SHA-256 (to tell checkpoints apart, not to secure them)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()[:16]


def weights_sha256(ckpt: Path) -> str:
    """The first 16 hex digits of the SHA-256 of a checkpoint's weights alone (``state_dict``: names,
    dtypes, shapes and values, in name order). A checkpoint file also stores the code's
    hyperparameters, so two files of the same weights written by two commits have two file
    digests and one weights digest."""
    h = hashlib.sha256()
    for name, value in sorted(torch_load(ckpt)["state_dict"].items()):
        h.update(f"{name}:{value.dtype}:{tuple(value.shape)}".encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:12]


SETTINGS = ("policy", "mae", "eval", "episodes", "selector", "resnet")
"""The parts of the size file that the whole-file digest (the first way rows were stored) read."""


def settings_digest(s: dict) -> str:
    """Digest of every part of the size file: how rows were stored before they had their own."""
    return digest({k: s.get(k) for k in SETTINGS})


def row_settings(method: str, views, s: dict, args=(), epochs: int | None = None) -> str:
    """Digest of the parts of size ``s`` that a row of ``method``, ``views`` and extra ``args`` reads.

    A ResNet row reads its own decoder family's ResNet only, not the MV-MAE's pretraining or the
    selector; an MAE row does not read the ResNet; only MAE-Select (``views`` None, or ``"select"``
    as stored) reads the selector; only diffusion rows read ``diffusion``. Changing the stage-0
    epochs therefore reruns the MAE rows and keeps the ResNet baselines, and a diffusion setting
    keeps the ACT rows. Under a wall-clock ``budget`` the row's own ``epochs`` count too.
    """
    parts = {k: s.get(k) for k in ("policy", "eval", "episodes")}
    if s.get("cameras"):  # only then: the rows of the task's own pair keep their digests
        parts["cameras"] = s["cameras"]
    if s.get("budget"):
        parts["budget"], parts["epochs"] = s["budget"], epochs
    decoder = decoder_of(method, args)
    if method.startswith("mae"):
        parts["mae"] = s.get("mae")
    else:
        parts["resnet"] = (s.get("resnet") or {}).get(decoder)
    if views is None or views == "select":
        parts["selector"] = s.get("selector")
    if decoder == "diffusion" and s.get("diffusion"):
        parts["diffusion"] = s["diffusion"]
    return digest(parts)


def older_digests(r: dict, s: dict) -> set[str]:
    """The digests a row run with size ``s`` was stored under before :func:`row_settings`: the whole
    file's, then (until the ``diffusion`` part) one that read the whole ``resnet`` part."""
    keys = ["policy", "eval", "episodes", "mae" if r["method"].startswith("mae") else "resnet"]
    if r["views"] is None or r["views"] == "select":
        keys.append("selector")
    return {settings_digest(s), digest({k: s.get(k) for k in keys})}


def give_rows_own_settings(results: dict) -> bool:
    """Rows stored under an older digest (:func:`older_digests`) of the size they ran with get the
    current one, so a later change to a part they do not read keeps them; True if any row changed."""
    changed = False
    size = results.get("size")
    if not size:
        return changed
    for r in results.get("rows", {}).values():
        now = row_settings(r["method"], r["views"], size, r.get("extra_args", ()), r.get("epochs"))
        if r.get("settings") != now and r.get("settings") in older_digests(r, size):
            r["settings"], changed = now, True
    return changed


def row_is_current(r: dict, s: dict) -> bool:
    """Whether stored row ``r`` was run with the parts of size ``s`` it depends on."""
    return r.get("settings") == row_settings(
        r["method"], r["views"], s, r.get("extra_args", ()), r.get("epochs")
    )


def current_mae(mae: dict | None) -> str | None:
    """The SHA-256 prefix of the task's MV-MAE checkpoint as it is on disk now (None before stage 0
    ran on this machine). Read from the file, not the record: a machine that pretrained again may
    have written other weights to the same path."""
    ckpt = Path(mae["ckpt"]) if mae and mae.get("ckpt") else None
    return file_sha256(ckpt) if ckpt is not None and ckpt.exists() else None


def on_other_mae(r: dict, mae_sha: str | None) -> bool:
    """Whether stored row ``r`` was trained on another MV-MAE than ``mae_sha`` (the task's now).
    Pretraining is not bitwise repeatable across machines, so one table's MAE rows must share it."""
    return bool(mae_sha and r.get("mae_ckpt_sha256") and r["mae_ckpt_sha256"] != mae_sha)


def on_other_data(r: dict, data_sha: str | None) -> bool:
    """Whether stored row ``r`` was trained on other demonstrations than ``data_sha`` (the task's
    now). Machines do not all collect the same demonstrations from the same seeds, and a row kept
    from another machine's collection must not be compared with this one's rows. Rows stored before
    rows recorded their demonstrations are not known to differ."""
    return bool(data_sha and r.get("data_sha256") and r["data_sha256"] != data_sha)


def stale_note(r: dict, d: dict) -> str:
    """What a runs table says after stored row ``r`` of results ``d`` that does not belong in its
    tables: run with other settings, on other demonstrations, or on another MV-MAE than the
    task's ("" if none)."""
    if not row_is_current(r, d["size"]):
        return " (other settings: not in the tables above)"
    data = (d.get("collect") or {}).get("data_sha256")
    if on_other_data(r, data):
        return f" (on demonstrations {r['data_sha256'][:8]}, not the task's {data[:8]})"
    mae = (d.get("mae") or {}).get("ckpt_sha256")
    if on_other_mae(r, mae):
        return f" (on MV-MAE {r['mae_ckpt_sha256'][:8]}, not the task's {mae[:8]})"
    return ""


def parts_of(digests: dict[str, str]) -> dict[str, str]:
    """The ``physics`` and ``images`` digests of ``data_digests``'s answer, without ``all``."""
    return {k: v for k, v in digests.items() if k != "all"}


def data_digest(data: Path, episodes: int) -> str:
    """SHA-256 prefix of the first ``episodes`` demonstrations' arrays (actions, states, images), in
    order: whether two machines collected the same demonstrations (MuJoCo is deterministic on one
    machine, not always across them)."""
    return data_digests(data, episodes)["all"]


def data_digests(data: Path, episodes: int) -> dict[str, str]:
    """The digest of every array (``all``, as ``data_digest``), and of its two parts: ``physics``
    (actions and states) and ``images`` (``observations/images/*``). Where two machines'
    demonstrations differ, these say whether the simulation or only the rendering did.

    Reading every array costs seconds at CPU size and more at paper size, on every call, so the
    digests are kept in ``data/../logs/data_digest.json`` beside the files' names, sizes and
    modification times, and read again only when one of those changed."""
    from maeselect.sim.episode_io import episode_path

    files = [episode_path(data, i) for i in range(episodes)]
    stamp = [[f.name, f.stat().st_size, f.stat().st_mtime_ns] for f in files]
    cache = data.parent / "logs" / "data_digest.json"
    kept = json.loads(cache.read_text()) if cache.exists() else {}
    if kept.get("files") == stamp and "parts" in kept:
        return {"all": kept["data_sha256"], **kept["parts"]}
    now = _read_digests(files)
    cache.parent.mkdir(parents=True, exist_ok=True)
    atomic_json(cache, {"files": stamp, "data_sha256": now["all"], "parts": parts_of(now)})
    return now


IMAGES = "observations/images"


def final_states(data: Path, episodes: int) -> list[list[float]]:
    """The last recorded joint state of each of the first ``episodes`` demonstrations, ``[E][Q]``.

    Two machines' digests say only whether their demonstrations differ; these say by how much
    (``state_gap``), so that a bit-level difference in the simulation is told from another
    trajectory."""
    from maeselect.sim.episode_io import episode_path, read_episode

    return [
        [float(x) for x in read_episode(episode_path(data, i), cameras=[]).qpos[-1]] for i in range(episodes)
    ]


def state_gap(a: list[list[float]] | None, b: list[list[float]] | None) -> float | None:
    """The largest absolute difference between two ``final_states`` answers (None where either is
    missing or they do not have the same shape)."""
    if not a or not b or len(a) != len(b) or any(len(x) != len(y) for x, y in zip(a, b, strict=True)):
        return None
    return max(abs(u - v) for x, y in zip(a, b, strict=True) for u, v in zip(x, y, strict=True))


def _read_digests(files: list[Path]) -> dict[str, str]:
    import h5py

    hs = {k: hashlib.sha256() for k in ("all", "physics", "images")}
    for path in files:
        with h5py.File(path, "r") as f:
            for key in sorted(_datasets(f)):
                part = hs["images" if key.startswith(IMAGES) else "physics"]
                for h in (hs["all"], part):
                    h.update(key.encode())
                    h.update(f[key][()].tobytes())
    return {k: h.hexdigest()[:16] for k, h in hs.items()}


def _datasets(f) -> list[str]:
    """The path of every dataset in an open HDF5 file."""
    names: list[str] = []
    f.visititems(lambda name, obj: names.append(name) if hasattr(obj, "dtype") else None)
    return names


def atomic_copy(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` through a temporary file and a rename: whole or not at all."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f"{dst.name}.{os.getpid()}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def install_mae(
    given: Path,
    ckpt: Path,
    record: Path,
    want: str,
    data_sha: str,
    data_parts: dict | None = None,
    data: Path | None = None,
    episodes: int = 0,
) -> dict:
    """Make ``given`` (a ``--export-mae`` checkpoint, with its ``.json`` beside it) this task's
    MV-MAE, after checking it was pretrained with this size's settings on these demonstrations.
    ``data_parts``: these demonstrations' ``physics`` and ``images`` digests, to name which differ;
    ``data``, ``episodes``: where they are, to say by how much (``final_states``, read only then)."""
    meta_file = given.with_suffix(".json")
    if not given.is_file() or not meta_file.is_file():
        raise SystemExit(
            f"reproduce: --mae-ckpt {given}: needs the file and {meta_file.name} beside it (--export-mae)"
        )
    meta = json.loads(meta_file.read_text())
    if meta.get("settings") != want:
        raise SystemExit(
            f"reproduce: --mae-ckpt {given} was pretrained with MV-MAE settings {meta.get('settings')}, "
            f"this size file's are {want}: pretrain here instead (leave out --mae-ckpt)"
        )
    if meta.get("data_sha256") != data_sha:
        then, now = meta.get("data_parts_sha256") or {}, data_parts or {}
        which = [k for k in ("physics", "images") if k in then and k in now and then[k] != now[k]]
        part = f"; they differ in: {', '.join(which)}" if which else ""
        now_states = final_states(data, episodes) if data is not None and meta.get("final_qpos") else None
        if (gap := state_gap(meta.get("final_qpos"), now_states)) is not None:
            part += "; the episodes' last joint states " + (
                f"differ by at most {gap:.3g}" if gap else "are the same"
            )
        raise SystemExit(
            f"reproduce: --mae-ckpt {given} was pretrained on demonstrations {meta.get('data_sha256')}, "
            f"these are {data_sha} (collected on another machine?{part}): pretrain here instead"
        )
    if file_sha256(given) != meta.get("ckpt_sha256"):
        raise SystemExit(f"reproduce: --mae-ckpt {given}: its sha256 is not the one {meta_file.name} records")
    atomic_copy(given, ckpt)
    out = {
        **{k: v for k, v in meta.items() if k != "final_qpos"},
        "ckpt": str(ckpt),
        "imported_from": str(given),
    }
    atomic_json(record, out)
    return out


def export_mae(work: Path, out: Path, episodes: int) -> None:
    """Write this task's MV-MAE to ``out`` and its record (settings, demonstrations, sha256) to
    ``out`` with ``.json``, so that another machine's rows can load the same weights (--mae-ckpt).
    The record keeps the demonstrations' ``physics`` and ``images`` digests too (``episodes`` of
    them), so that a machine whose demonstrations differ is told which part does."""
    record = work / "logs" / "mae.json"
    if not record.exists():
        raise SystemExit(f"reproduce: --export-mae: no MV-MAE in {work} yet (run an MAE row first)")
    meta = json.loads(record.read_text())
    ckpt = Path(meta["ckpt"])
    sha = file_sha256(ckpt)
    if not meta.get("data_sha256"):
        raise SystemExit(
            f"reproduce: --export-mae: {record} names no demonstrations (pretrained by older code)"
        )
    atomic_copy(ckpt, out)
    keep = ("settings", "data_sha256", "train_wall_s")
    parts = data_digests(work / "data", episodes)
    if parts["all"] != meta["data_sha256"]:
        raise SystemExit(f"reproduce: --export-mae: {work / 'data'} is no longer the data {record} names")
    atomic_json(
        out.with_suffix(".json"),
        {
            **{k: meta[k] for k in keep if k in meta},
            "data_parts_sha256": parts_of(parts),
            "ckpt_sha256": sha,
            "weights_sha256": weights_sha256(ckpt),
            "final_qpos": final_states(work / "data", episodes),
        },
    )
    print(f"wrote {out} (sha256 {sha[:8]}) and {out.with_suffix('.json').name}")
