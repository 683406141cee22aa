"""darl's HDF5 glue (h5py): reads D4RL / Minari files into plain arrays, writes D4RL layout.

Every failure is raised as DatasetError(key, message) so the Rust side can name the file and
the key. Shapes, NaN/Inf and dims are checked in Rust (src/data/).
"""
import os

import numpy as np


class DatasetError(Exception):
    def __init__(self, key, message):
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


def _open(path):
    import h5py

    if not os.path.exists(path):
        raise DatasetError("<file>", "does not exist")
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise DatasetError("<file>", f"not a readable HDF5 file ({e})") from None


def _read(f, key, kinds, required=True):
    if key not in f:
        if required:
            raise DatasetError(key, "missing key")
        return None
    obj = f[key]
    if not hasattr(obj, "dtype"):
        raise DatasetError(key, "is a group, expected a dataset")
    if obj.dtype.kind not in kinds:
        raise DatasetError(key, f"has dtype {obj.dtype}, expected one of kinds {sorted(kinds)}")
    try:
        arr = obj[()]
    except Exception as e:  # truncated or corrupt chunk
        raise DatasetError(key, f"cannot be read ({e})") from None
    return arr


def _f32(a):
    return None if a is None else np.ascontiguousarray(a, dtype=np.float32)


def _flag(a):
    return None if a is None else np.ascontiguousarray(a, dtype=bool)


def read_d4rl(path):
    """D4RL v2 layout. Returns a dict of float32 / bool arrays plus 'dtype' and 'metadata'."""
    with _open(path) as f:
        obs = _read(f, "observations", "f")
        out = {
            "dtype": str(obs.dtype),
            "observations": _f32(obs),
            "actions": _f32(_read(f, "actions", "f")),
            "rewards": _f32(_read(f, "rewards", "fiu")),
            "terminals": _flag(_read(f, "terminals", "biuf")),
            "timeouts": _flag(_read(f, "timeouts", "biuf", required=False)),
            "next_observations": _f32(_read(f, "next_observations", "f", required=False)),
            "qpos": _f32(_read(f, "infos/qpos", "f", required=False)),
            "qvel": _f32(_read(f, "infos/qvel", "f", required=False)),
            "metadata": {},
        }
        if "metadata" in f and hasattr(f["metadata"], "keys"):
            for k, v in f["metadata"].attrs.items():
                out["metadata"][str(k)] = str(v)
            for k in f["metadata"].keys():
                obj = f["metadata"][k]
                if hasattr(obj, "shape") and obj.shape == ():
                    v = obj[()]
                    out["metadata"][str(k)] = v.decode() if isinstance(v, bytes) else str(v)
        return out


def read_minari(path):
    """Minari layout: one `episode_k` group per episode with T+1 observations."""
    with _open(path) as f:
        names = sorted((k for k in f.keys() if k.startswith("episode_")),
                       key=lambda k: int(k.split("_")[1]) if k.split("_")[1].isdigit() else -1)
        if not names:
            raise DatasetError("episode_*", "no episode groups (is this a Minari main_data.hdf5?)")
        obs, nxt, act, rew, term, trunc = [], [], [], [], [], []
        dtype = None
        for name in names:
            g = f[name]
            o = _read(g, "observations", "f")
            if not hasattr(o, "shape"):
                raise DatasetError(f"{name}/observations", "dict observations are not supported")
            dtype = dtype or str(o.dtype)
            a = _read(g, "actions", "f")
            T = a.shape[0]
            if o.shape[0] != T + 1:
                raise DatasetError(f"{name}/observations",
                                   f"has {o.shape[0]} rows, expected actions+1 = {T + 1}")
            r = _read(g, "rewards", "fiu")
            te = _read(g, "terminations", "biuf")
            tr = _read(g, "truncations", "biuf")
            for key, arr in (("rewards", r), ("terminations", te), ("truncations", tr)):
                if arr.shape[0] != T:
                    raise DatasetError(f"{name}/{key}", f"has {arr.shape[0]} rows, expected {T}")
            obs.append(o[:-1]); nxt.append(o[1:]); act.append(a)
            rew.append(r); term.append(te); trunc.append(tr)
        cat = np.concatenate
        return {
            "dtype": dtype,
            "observations": _f32(cat(obs)),
            "next_observations": _f32(cat(nxt)),
            "actions": _f32(cat(act)),
            "rewards": _f32(cat(rew)),
            "terminals": _flag(cat(term)),
            "timeouts": _flag(cat(trunc)),
            "qpos": None,
            "qvel": None,
            "metadata": {str(k): str(v) for k, v in f.attrs.items()},
        }


def write_d4rl(path, arrays, metadata):
    """Atomic write: a temp file beside `path`, fsync, then rename over the final name.

    arrays: name -> numpy array (names may contain '/', e.g. 'infos/qpos');
    metadata: name -> str | float | int | numpy array, stored under metadata/.
    """
    import h5py

    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = os.path.join(d, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            for k, v in arrays.items():
                f.create_dataset(k, data=np.asarray(v), compression="gzip", compression_opts=1)
            for k, v in metadata.items():
                f.create_dataset(f"metadata/{k}", data=v)
            f.flush()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dfd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def read(path):
    """D4RL or Minari, told apart by the file's top-level keys."""
    with _open(path) as f:
        keys = list(f.keys())
    if "observations" in keys:
        out = read_d4rl(path)
        out["format"] = "d4rl"
    elif any(k.startswith("episode_") for k in keys):
        out = read_minari(path)
        out["format"] = "minari"
    else:
        raise DatasetError("observations", f"missing key (top-level keys: {keys[:10]})")
    return out


def read_ood(path):
    """An anomaly-detection .npz: `x` (n × d) with `y` (n or n × 1, 1 = anomaly), or the DAGMM
    KDDCUP layout `kdd` (label in the last column). Returns (x float32 [n, d], y float32 [n])."""
    if not os.path.exists(path):
        raise DatasetError("<file>", "does not exist")
    try:
        z = np.load(path)
    except Exception as e:  # noqa: BLE001 - any unreadable file is one clear error
        raise DatasetError("<file>", f"not a readable .npz file ({type(e).__name__}: {e})")
    keys = list(getattr(z, "files", []))
    if "x" in keys and "y" in keys:
        x, y = np.asarray(z["x"]), np.asarray(z["y"])
    elif "kdd" in keys:
        a = np.asarray(z["kdd"])
        if a.ndim != 2 or a.shape[1] < 2:
            raise DatasetError("kdd", f"needs shape (n, d + 1), got {list(a.shape)}")
        x, y = a[:, :-1], a[:, -1]
    else:
        raise DatasetError("<file>", f"needs arrays `x` and `y`, or `kdd`; has {keys}")
    if x.ndim != 2:
        raise DatasetError("x", f"needs shape (n, d), got {list(x.shape)}")
    y = y.reshape(-1)
    if y.shape[0] != x.shape[0]:
        raise DatasetError("y", f"has {y.shape[0]} rows, but x has {x.shape[0]}")
    if not np.isfinite(x).all():
        raise DatasetError("x", "has non-finite values")
    if not np.isin(y, [0, 1]).all():
        raise DatasetError("y", "labels must be 0 (normal) or 1 (anomaly)")
    return np.ascontiguousarray(x, dtype=np.float32), np.ascontiguousarray(y, dtype=np.float32)
