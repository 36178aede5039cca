"""Read and write demonstration datasets in robomimic's HDF5 layout.

The layout is exactly the one robomimic's own tools write (``scripts/dataset_states_to_obs.py``,
``scripts/split_train_val.py``) and read (``utils/dataset.py``, ``utils/file_utils.py``)::

    data                      attrs: total (int, sum of num_samples), env_args (JSON string)
    data/demo_<i>             attrs: num_samples (int), model_file (MJCF xml string), any extra attrs
    data/demo_<i>/actions     (N, A) float
    data/demo_<i>/rewards     (N,) float64
    data/demo_<i>/dones       (N,) int64
    data/demo_<i>/states      (N, S) float64   simulator states; restoring states[t] gives obs[t]
    data/demo_<i>/obs/<key>       (N, ...)
    data/demo_<i>/next_obs/<key>  (N, ...)     next_obs[t] is the observation after actions[t]
    mask/<filter_key>         (M,) bytes (dtype "S"): names of the demos in that subset

Demos are ordered as robomimic orders them: by the integer in ``demo_<i>``.

Reading files made by other tools:

* Extra datasets (e.g. ``obs/agentview_image`` uint8 images, ``dones`` stored as float or bool, extra
  per-demo datasets) are accepted; obs keys not requested are not loaded. Unknown per-demo datasets are
  ignored.
* ``num_samples`` missing: the length is taken from ``actions``; ``model_file`` missing: ``""``;
  ``total`` missing: not checked (present, it must equal the sum of the lengths).
* ``states`` missing (robomimic allows it for non-robosuite envs): ``states`` is an ``(N, 0)`` float64
  array; nothing that needs the simulator can use such a demo.
* ``next_obs`` missing (robomimic allows it; its loader only reads it when asked): it is derived by
  shifting, ``next_obs[t] = obs[t + 1]`` for ``t < N - 1``, and the last row, which the file does not
  hold, repeats ``obs[N - 1]``. The record is flagged ``next_obs_derived=True`` so callers can drop the
  last transition, and :meth:`phirl_gym.data.annotations.AnnotationSet.validate_against` refuses a
  boundary at index ``N`` for such a demo (the state after the last action is unknown).
* ``env_args`` is required (robomimic needs it to rebuild the env), as are ``actions``, ``rewards``,
  ``dones`` and the ``obs`` group.

Every inconsistency raises :class:`~phirl_gym.errors.DatasetError` whose message starts with the file and
the HDF5 field, e.g. ``demos.hdf5: data/demo_3/actions: ...``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from phirl_gym.data._atomic import atomic_path
from phirl_gym.errors import DatasetError

__all__ = [
    "DemoRecord",
    "RobomimicDataset",
    "demo_sort_key",
    "read_robomimic",
    "write_robomimic",
]

_DEMO_NAME = re.compile(r"^demo_(\d+)$")
_RESERVED_ATTRS = ("num_samples", "model_file")


def demo_sort_key(name: str) -> int:
    """Robomimic's demo order: the integer after ``demo_`` (``demo_10`` sorts after ``demo_9``).

    Args:
        name: A demo name ``demo_<i>``.

    Returns:
        The integer ``i``.

    Raises:
        ValueError: If the name is not ``demo_<non-negative integer>``.
    """
    match = _DEMO_NAME.match(name)
    if match is None:
        raise ValueError(f"demo name {name!r} is not of the form demo_<integer>")
    return int(match.group(1))


@dataclass(eq=False)
class DemoRecord:
    """One demonstration, as stored under ``data/<name>``.

    Attributes:
        name: Group name, ``"demo_<i>"``.
        obs: Observation key -> ``(N, ...)`` array; ``obs[k][t]`` is observed before ``actions[t]``.
        next_obs: Observation key -> ``(N, ...)`` array observed after ``actions[t]``.
        actions: ``(N, A)`` float actions.
        rewards: ``(N,)`` float64 environment rewards.
        dones: ``(N,)`` int64, 1 where the episode ended at that step.
        states: ``(N, S)`` float64 simulator states (``S == 0`` when the file stores none).
        model_file: MJCF xml of the scene (``""`` for non-robosuite envs).
        attrs: Extra demo attributes (operator, skill, success, seed, ...). ``num_samples`` and
            ``model_file`` are written automatically and never appear here.
        next_obs_derived: True when the file had no ``next_obs`` and it was derived by shifting ``obs``
            (the last row then repeats the last observation; see the module docstring).
    """

    name: str
    obs: dict[str, np.ndarray]
    next_obs: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    states: np.ndarray
    model_file: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)
    next_obs_derived: bool = False

    @property
    def num_samples(self) -> int:
        """Number of steps ``N`` (rows of ``actions``)."""
        return int(np.shape(self.actions)[0])


@dataclass(eq=False)
class RobomimicDataset:
    """A validated robomimic dataset held in memory.

    Attributes:
        path: File it was read from.
        env_args: Parsed ``data.attrs["env_args"]`` (``env_name``, ``env_type``, ``env_kwargs``).
        demos: Loaded demos in robomimic's order (only those of ``filter_key`` when one was given).
        masks: Every mask in the file: filter key -> demo names (in stored order).
        obs_keys: Observation keys loaded (the requested ones, or every key of the file in sorted order).
        filter_key: The mask the demos were restricted to, or None.
        total: ``data.attrs["total"]`` if present, else the sum of every demo length in the file.
    """

    path: Path
    env_args: dict[str, Any]
    demos: list[DemoRecord]
    masks: dict[str, list[str]]
    obs_keys: list[str]
    filter_key: str | None = None
    total: int = 0

    def __len__(self) -> int:
        return len(self.demos)

    def __iter__(self) -> Iterator[DemoRecord]:
        return iter(self.demos)

    @property
    def names(self) -> list[str]:
        """Names of the loaded demos, in order."""
        return [d.name for d in self.demos]

    @property
    def env_name(self) -> str:
        """``env_args["env_name"]`` (``""`` when absent)."""
        return str(self.env_args.get("env_name", ""))

    @property
    def obs_key_dims(self) -> dict[str, int]:
        """Flattened width of each loaded observation key."""
        if not self.demos:
            return {}
        first = self.demos[0]
        return {k: int(np.prod(first.obs[k].shape[1:], dtype=np.int64)) for k in self.obs_keys}

    def demo(self, demo: str | int | DemoRecord) -> DemoRecord:
        """Look up a demo by name, by position, or return a record unchanged.

        Args:
            demo: ``"demo_3"``, a position in :attr:`demos`, or a :class:`DemoRecord`.

        Returns:
            The record.

        Raises:
            DatasetError: If no loaded demo has that name or position.
        """
        if isinstance(demo, DemoRecord):
            return demo
        if isinstance(demo, (int, np.integer)):
            if not 0 <= int(demo) < len(self.demos):
                raise DatasetError(f"{self.path}: demo index {int(demo)} out of range [0, {len(self.demos)})")
            return self.demos[int(demo)]
        for record in self.demos:
            if record.name == demo:
                return record
        where = f" (filter key {self.filter_key!r})" if self.filter_key else ""
        raise DatasetError(
            f"{self.path}: data/{demo}: no such demo among the {len(self.demos)} loaded{where}"
        )

    def _keys(self, obs_keys: Sequence[str] | None) -> list[str]:
        keys = list(self.obs_keys if obs_keys is None else obs_keys)
        missing = [k for k in keys if k not in self.obs_keys]
        if missing:
            raise DatasetError(
                f"{self.path}: obs/{missing[0]}: obs key not loaded (loaded: {', '.join(self.obs_keys)})"
            )
        if not keys:
            raise DatasetError(f"{self.path}: obs: no observation keys requested")
        return keys

    def flat_obs(self, demo: str | int | DemoRecord, obs_keys: Sequence[str] | None = None) -> np.ndarray:
        """Concatenate ``obs[k]`` (each flattened per step) over ``obs_keys`` in order.

        Args:
            demo: Demo name, position or record.
            obs_keys: Keys to concatenate; default :attr:`obs_keys`.

        Returns:
            ``(N, D)`` float32.
        """
        record = self.demo(demo)
        keys = self._keys(obs_keys)
        return _concat(record.obs, keys, record.num_samples)

    def flat_next_obs(
        self, demo: str | int | DemoRecord, obs_keys: Sequence[str] | None = None
    ) -> np.ndarray:
        """Like :meth:`flat_obs` for ``next_obs``: ``(N, D)`` float32."""
        record = self.demo(demo)
        keys = self._keys(obs_keys)
        return _concat(record.next_obs, keys, record.num_samples)

    def demo_states(self, demo: str | int | DemoRecord, obs_keys: Sequence[str] | None = None) -> np.ndarray:
        """Every state of the demo: the obs rows plus the last ``next_obs``, ``(N + 1, D)`` float32.

        Row ``b`` is the state before action ``b``; row ``N`` is the state after the last action (a
        repeat of row ``N - 1`` when ``next_obs`` was derived, see :class:`DemoRecord`).
        """
        record = self.demo(demo)
        keys = self._keys(obs_keys)
        obs = _concat(record.obs, keys, record.num_samples)
        nxt = _concat(record.next_obs, keys, record.num_samples)
        return np.concatenate([obs, nxt[-1:]], axis=0)


def _concat(arrays: Mapping[str, np.ndarray], keys: Sequence[str], n: int) -> np.ndarray:
    parts = [np.asarray(arrays[k]).reshape(n, -1).astype(np.float32, copy=False) for k in keys]
    return np.concatenate(parts, axis=1) if parts else np.zeros((n, 0), np.float32)


# --------------------------------------------------------------------------------------------- writing


def _attr_value(value: Any, where: str) -> Any:
    if isinstance(value, (bool, np.bool_, int, np.integer, float, np.floating, str, np.str_)):
        return value
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode("utf-8")
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf":
            return arr
        if arr.dtype.kind == "U":
            return np.array([str(v) for v in arr.ravel()], dtype=h5py.string_dtype()).reshape(arr.shape)
    raise DatasetError(f"{where}: unsupported attribute type {type(value).__name__} (use bool/int/float/str)")


def _nonfinite(arr: np.ndarray) -> str | None:
    """A description of the first NaN/Inf of ``arr``, or None when every value is finite."""
    if arr.dtype.kind in "fc" and arr.size and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        count = int(np.count_nonzero(~np.isfinite(arr)))
        return f"non-finite value {float(arr[bad])} at index {bad} ({count} in total)"
    return None


def _check_finite(arr: np.ndarray, where: str) -> None:
    problem = _nonfinite(arr)
    if problem is not None:
        raise DatasetError(f"{where}: {problem}")


def _numeric(value: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: not an array ({exc})") from None
    if arr.dtype.kind not in "biuf":
        raise DatasetError(f"{where}: expected numeric data, got dtype {arr.dtype}")
    return arr


def _check_demo_for_write(demo: DemoRecord, path: str) -> dict[str, np.ndarray]:
    prefix = f"{path}: data/{demo.name}"
    try:
        demo_sort_key(demo.name)
    except ValueError as exc:
        raise DatasetError(f"{prefix}: {exc}") from None
    actions = _numeric(demo.actions, f"{prefix}/actions")
    if actions.ndim != 2:
        raise DatasetError(f"{prefix}/actions: expected a (N, A) numeric array, got shape {actions.shape}")
    if actions.dtype.kind != "f":
        actions = actions.astype(np.float64)
    n = actions.shape[0]
    if n == 0:
        raise DatasetError(f"{prefix}/actions: demo has no steps")
    out: dict[str, np.ndarray] = {"actions": actions}
    out["rewards"] = _numeric(demo.rewards, f"{prefix}/rewards").astype(np.float64, copy=False)
    dones = _numeric(demo.dones, f"{prefix}/dones")
    if dones.size and np.any((dones != 0) & (dones != 1)):
        raise DatasetError(f"{prefix}/dones: values must be 0 or 1")
    out["dones"] = dones.astype(np.int64)
    states = _numeric(demo.states, f"{prefix}/states").astype(np.float64, copy=False)
    if states.ndim == 1 and states.size == 0:
        states = states.reshape(n, 0)
    out["states"] = states
    for key, want_ndim in (("rewards", 1), ("dones", 1), ("states", 2)):
        arr = out[key]
        if arr.ndim != want_ndim or arr.shape[0] != n:
            raise DatasetError(f"{prefix}/{key}: shape {arr.shape} does not match {n} actions")
    if not demo.obs:
        raise DatasetError(f"{prefix}/obs: no observation keys")
    if set(demo.next_obs) != set(demo.obs):
        raise DatasetError(
            f"{prefix}/next_obs: keys {sorted(demo.next_obs)} differ from obs keys {sorted(demo.obs)}"
        )
    for group, arrays in (("obs", demo.obs), ("next_obs", demo.next_obs)):
        for key, value in arrays.items():
            if not isinstance(key, str) or not key or "/" in key:
                raise DatasetError(f"{prefix}/{group}: invalid observation key {key!r}")
            arr = _numeric(value, f"{prefix}/{group}/{key}")
            if arr.ndim < 1 or arr.shape[0] != n:
                raise DatasetError(f"{prefix}/{group}/{key}: shape {arr.shape} does not match {n} actions")
            if arr.shape[1:] != np.shape(demo.obs[key])[1:]:
                raise DatasetError(
                    f"{prefix}/{group}/{key}: shape {arr.shape} differs from obs/{key} "
                    f"{np.shape(demo.obs[key])}"
                )
            out[f"{group}/{key}"] = arr
    for key, arr in out.items():
        _check_finite(arr, f"{prefix}/{key}")
    for key in demo.attrs:
        if key in _RESERVED_ATTRS:
            raise DatasetError(f"{prefix}: attrs[{key!r}] is written automatically; remove it from attrs")
    return out


def write_robomimic(
    path: str | os.PathLike[str],
    demos: Sequence[DemoRecord],
    env_args: Mapping[str, Any],
    masks: Mapping[str, Sequence[str]] | None = None,
    *,
    compression: str | None = None,
) -> Path:
    """Write demos to ``path`` in robomimic's layout, atomically.

    Everything is validated before the file is created; the data goes to ``<dir>/.<name>.tmp-<pid>``,
    is fsynced and then renamed onto ``path``, so an interrupted or failed write never leaves a partial
    file at ``path`` (an existing file there is only replaced on success).

    Args:
        path: Destination ``.hdf5`` file.
        demos: Records to store; names must be unique ``demo_<i>``. Written in the given order; readers
            (ours and robomimic's) order them by the integer in the name.
        env_args: robomimic env metadata (``env_name``, ``env_type``, ``env_kwargs``), stored as JSON in
            ``data.attrs["env_args"]``.
        masks: Optional filter key -> demo names, stored as ``mask/<key>`` byte strings.
        compression: Optional h5py compression for every dataset (e.g. ``"gzip"``).

    Returns:
        The destination path.

    Raises:
        DatasetError: On inconsistent demos (lengths, NaN/Inf, names), masks naming unknown demos, or an
            env_args that is not a JSON-serialisable mapping.
    """
    target = Path(path)
    where = os.fspath(path)
    env_json = _check_write_args(where, demos, env_args)
    arrays = [_check_demo_for_write(d, where) for d in demos]
    attrs = [
        {k: _attr_value(v, f"{where}: data/{d.name}.attrs[{k!r}]") for k, v in d.attrs.items()} for d in demos
    ]
    mask_arrays = _mask_arrays(where, masks, {d.name for d in demos})
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as tmp, h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = _write_demos(data, demos, arrays, attrs, compression)
        data.attrs["env_args"] = env_json
        if mask_arrays:
            mask = f.create_group("mask")
            for key, arr in mask_arrays.items():
                mask.create_dataset(key, data=arr)
    return target


def _check_write_args(where: str, demos: Sequence[DemoRecord], env_args: Mapping[str, Any]) -> str:
    """Check that there are demos with unique names and JSON-serialisable env_args; the env_args JSON."""
    if not demos:
        raise DatasetError(f"{where}: data: no demos to write")
    names = [d.name for d in demos]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise DatasetError(f"{where}: data/{dupes[0]}: duplicate demo name")
    if not isinstance(env_args, Mapping):
        raise DatasetError(
            f"{where}: data.attrs[env_args]: expected a mapping, got {type(env_args).__name__}"
        )
    try:
        return json.dumps(dict(env_args), indent=4)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: data.attrs[env_args]: not JSON-serialisable ({exc})") from None


def _mask_arrays(
    where: str, masks: Mapping[str, Sequence[str]] | None, known: set[str]
) -> dict[str, np.ndarray]:
    """Each mask as the byte-string array to store, checking its name and that it names known demos."""
    mask_arrays: dict[str, np.ndarray] = {}
    for key, members in (masks or {}).items():
        if not key or "/" in key:
            raise DatasetError(f"{where}: mask/{key}: invalid filter key name")
        members = [str(m) for m in members]
        unknown = [m for m in members if m not in known]
        if unknown:
            raise DatasetError(f"{where}: mask/{key}: names demo {unknown[0]!r} which is not in the dataset")
        mask_arrays[key] = np.array(members, dtype="S")
    return mask_arrays


def _write_demos(
    data: h5py.Group,
    demos: Sequence[DemoRecord],
    arrays: Sequence[dict[str, np.ndarray]],
    attrs: Sequence[dict[str, Any]],
    compression: str | None,
) -> int:
    """Write each demo's checked arrays and attributes under ``data``; the total number of samples."""
    total = 0
    for demo, demo_arrays, demo_attrs in zip(demos, arrays, attrs, strict=True):
        grp = data.create_group(demo.name)
        for key, arr in demo_arrays.items():
            grp.create_dataset(key, data=arr, compression=compression if arr.size else None)
        grp.attrs["num_samples"] = demo.num_samples
        grp.attrs["model_file"] = str(demo.model_file)
        for key, value in demo_attrs.items():
            grp.attrs[key] = value
        total += demo.num_samples
    return total


# --------------------------------------------------------------------------------------------- reading


def _native(value: Any) -> Any:
    """h5py attribute value -> plain Python (bool/int/float/str, lists for arrays)."""
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "SO":
            return [_native(v) for v in value.tolist()]
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


class _Reader:
    """Reads one file; every failure names the file and the field being read."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.where = os.fspath(path)

    def fail(self, field_name: str, message: str) -> DatasetError:
        return DatasetError(f"{self.where}: {field_name}: {message}")

    def dataset(self, grp: h5py.Group, key: str, field_name: str, required: bool = True) -> np.ndarray | None:
        try:
            node = grp.get(key)
        except (OSError, RuntimeError, KeyError) as exc:
            raise self.fail(field_name, f"unreadable ({exc})") from None
        if node is None:
            if required:
                raise self.fail(field_name, "missing")
            return None
        if not isinstance(node, h5py.Dataset):
            raise self.fail(field_name, f"expected a dataset, found a {type(node).__name__}")
        if node.shape is None:
            raise self.fail(field_name, "empty dataset (no shape)")
        try:
            arr = node[()]
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            raise self.fail(field_name, f"unreadable, file truncated or corrupt? ({exc})") from None
        arr = np.asarray(arr)
        if arr.dtype.kind not in "biuf":
            raise self.fail(field_name, f"expected numeric data, got dtype {arr.dtype}")
        return arr

    def group(
        self, parent: h5py.Group, key: str, field_name: str, required: bool = True
    ) -> h5py.Group | None:
        try:
            node = parent.get(key)
        except (OSError, RuntimeError, KeyError) as exc:
            raise self.fail(field_name, f"unreadable ({exc})") from None
        if node is None:
            if required:
                raise self.fail(field_name, "missing group")
            return None
        if not isinstance(node, h5py.Group):
            raise self.fail(field_name, f"expected a group, found a {type(node).__name__}")
        return node

    def attrs(self, node: h5py.HLObject, field_name: str) -> dict[str, Any]:
        try:
            return {k: _native(node.attrs[k]) for k in node.attrs}
        except (OSError, RuntimeError, KeyError, TypeError) as exc:
            raise self.fail(field_name, f"unreadable attributes ({exc})") from None

    def read(self, obs_keys: Sequence[str] | None, filter_key: str | None) -> RobomimicDataset:
        if not self.path.exists():
            raise self.fail("file", "no such file")
        if self.path.is_dir():
            raise self.fail("file", "is a directory, expected an HDF5 file")
        size = self.path.stat().st_size
        if size == 0:
            raise self.fail("file", "empty file (0 bytes), not an HDF5 dataset")
        try:
            with open(self.path, "rb") as fh:
                head = fh.read(8)
        except OSError as exc:
            raise self.fail("file", f"unreadable ({exc})") from None
        if not h5py.is_hdf5(self.path):
            kind = "HDF5 signature missing" if head != b"\x89HDF\r\n\x1a\n" else "corrupt HDF5 superblock"
            raise self.fail("file", f"not an HDF5 file ({kind}, {size} bytes)")
        try:
            f = h5py.File(self.path, "r")
        except OSError as exc:
            raise self.fail("file", f"cannot open HDF5 file: truncated, corrupt or locked ({exc})") from None
        try:
            return self._read_open(f, obs_keys, filter_key)
        finally:
            f.close()

    def _read_open(
        self, f: h5py.File, obs_keys: Sequence[str] | None, filter_key: str | None
    ) -> RobomimicDataset:
        """Read the dataset from the open file ``f``."""
        data = self.group(f, "data", "data")
        assert data is not None
        data_attrs = self.attrs(data, "data.attrs")
        env_args = self._env_args(data_attrs)
        all_names = self._demo_names(data)
        masks = self._masks(f, set(all_names))
        if filter_key is not None:
            if filter_key not in masks:
                avail = ", ".join(sorted(masks)) or "none"
                raise self.fail(f"mask/{filter_key}", f"unknown filter key (available: {avail})")
            selected = sorted(set(masks[filter_key]), key=demo_sort_key)
        else:
            selected = all_names

        keys: list[str] | None = None if obs_keys is None else [str(k) for k in obs_keys]
        if keys is not None and len(set(keys)) != len(keys):
            raise self.fail("obs", f"duplicate obs keys requested: {keys}")
        demos, keys, total = self._load_demos(data, all_names, selected, keys)
        if "total" in data_attrs:
            stored = data_attrs["total"]
            if not isinstance(stored, (int, float)) or int(stored) != total:
                raise self.fail(
                    "data.attrs[total]", f"{stored!r} differs from the sum of num_samples {total}"
                )
        return RobomimicDataset(
            path=self.path,
            env_args=env_args,
            demos=demos,
            masks=masks,
            obs_keys=list(keys or []),
            filter_key=filter_key,
            total=total,
        )

    def _env_args(self, data_attrs: dict[str, Any]) -> dict[str, Any]:
        """The parsed ``data.attrs["env_args"]`` JSON object."""
        if "env_args" not in data_attrs:
            raise self.fail("data.attrs[env_args]", "missing (robomimic stores the env metadata JSON here)")
        try:
            env_args = json.loads(data_attrs["env_args"])
        except (TypeError, ValueError) as exc:
            raise self.fail("data.attrs[env_args]", f"not valid JSON ({exc})") from None
        if not isinstance(env_args, dict):
            raise self.fail("data.attrs[env_args]", f"expected a JSON object, got {type(env_args).__name__}")
        return env_args

    def _demo_names(self, data: h5py.Group) -> list[str]:
        """Every demo name under ``data``, in robomimic's order; any other entry is an error."""
        try:
            all_names = list(data.keys())
        except (OSError, RuntimeError) as exc:
            raise self.fail("data", f"unreadable group ({exc})") from None
        for name in all_names:
            if _DEMO_NAME.match(name) is None:
                raise self.fail(f"data/{name}", "unexpected entry, demo groups must be named demo_<integer>")
        if not all_names:
            raise self.fail("data", "no demos")
        all_names.sort(key=demo_sort_key)
        return all_names

    def _load_demos(
        self, data: h5py.Group, all_names: list[str], selected: list[str], keys: list[str] | None
    ) -> tuple[list[DemoRecord], list[str] | None, int]:
        """Load the selected demos and measure the others; the demos, their obs keys and the total length."""
        demos: list[DemoRecord] = []
        lengths: dict[str, int] = {}
        for name in all_names:
            grp = self.group(data, name, f"data/{name}")
            assert grp is not None
            if name in selected:
                record = self._demo(grp, name, keys)
                if keys is None:
                    keys = sorted(record.obs)
                demos.append(record)
                lengths[name] = record.num_samples
            else:
                lengths[name] = self._length(grp, name)
        return demos, keys, sum(lengths.values())

    def _masks(self, f: h5py.File, known: set[str]) -> dict[str, list[str]]:
        grp = self.group(f, "mask", "mask", required=False)
        if grp is None:
            return {}
        masks: dict[str, list[str]] = {}
        for key in grp:
            node = grp[key]
            if not isinstance(node, h5py.Dataset) or node.shape is None or len(node.shape) > 1:
                raise self.fail(f"mask/{key}", "expected a 1-D dataset of demo names")
            try:
                raw = node[()]
            except (OSError, RuntimeError, ValueError) as exc:
                raise self.fail(f"mask/{key}", f"unreadable ({exc})") from None
            values = np.atleast_1d(np.asarray(raw))
            if values.size and values.dtype.kind not in "SUO":
                raise self.fail(f"mask/{key}", f"expected demo names (strings), got dtype {values.dtype}")
            names = [_native(v) if not isinstance(v, str) else v for v in values.tolist()]
            for member in names:
                if not isinstance(member, str) or member not in known:
                    raise self.fail(
                        f"mask/{key}",
                        f"names demo {member!r} which is not in data/ (a stale mask? robomimic's "
                        "dataset_states_to_obs.py --n copies masks unchanged)",
                    )
            masks[key] = names
        return masks

    def _length(self, grp: h5py.Group, name: str) -> int:
        attrs = self.attrs(grp, f"data/{name}.attrs")
        if "num_samples" in attrs:
            return self._num_samples(attrs["num_samples"], name)
        try:
            node = grp["actions"]
            return int(node.shape[0])
        except (KeyError, OSError, RuntimeError, TypeError, IndexError):
            raise self.fail(f"data/{name}/actions", "missing") from None

    def _num_samples(self, value: Any, name: str) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value < 0:
            raise self.fail(
                f"data/{name}.attrs[num_samples]", f"expected a non-negative integer, got {value!r}"
            )
        return int(value)

    def _demo(self, grp: h5py.Group, name: str, keys: list[str] | None) -> DemoRecord:
        """Read and check the demo ``data/<name>`` (its ``keys`` observations; default every key)."""
        base = f"data/{name}"
        attrs = self.attrs(grp, f"{base}.attrs")
        actions = self._actions(grp, name, attrs)
        rewards, dones, states = self._step_data(grp, base, actions)
        obs = self._obs_group(grp, base, keys, actions.shape[0])
        next_obs, derived = self._next_obs_group(grp, base, obs, actions.shape[0])
        model_file = attrs.pop("model_file", "")
        attrs.pop("num_samples", None)
        return DemoRecord(
            name=name,
            obs=obs,
            next_obs=next_obs,
            actions=actions,
            rewards=rewards,
            dones=dones,
            states=states,
            model_file=str(model_file),
            attrs=attrs,
            next_obs_derived=derived,
        )

    def _actions(self, grp: h5py.Group, name: str, attrs: dict[str, Any]) -> np.ndarray:
        """The demo's ``(N, A)`` float actions, checked against ``num_samples``."""
        base = f"data/{name}"
        actions = self.dataset(grp, "actions", f"{base}/actions")
        assert actions is not None
        if actions.ndim != 2:
            raise self.fail(f"{base}/actions", f"expected shape (N, A), got {actions.shape}")
        if actions.dtype.kind != "f":
            actions = actions.astype(np.float64)
        n = actions.shape[0]
        if n == 0:
            raise self.fail(f"{base}/actions", "demo has no steps")
        if "num_samples" in attrs and self._num_samples(attrs["num_samples"], name) != n:
            raise self.fail(
                f"{base}.attrs[num_samples]", f"{attrs['num_samples']} differs from {n} rows of actions"
            )
        _check_finite_read(self, actions, f"{base}/actions")
        return actions

    def _step_data(
        self, grp: h5py.Group, base: str, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The demo's rewards, dones and states (``(N, 0)`` when absent), checked against the actions."""
        n = actions.shape[0]
        rewards = self.dataset(grp, "rewards", f"{base}/rewards")
        dones = self.dataset(grp, "dones", f"{base}/dones")
        states = self.dataset(grp, "states", f"{base}/states", required=False)
        assert rewards is not None and dones is not None
        for key, arr in (("rewards", rewards), ("dones", dones)):
            if arr.shape != (n,):
                raise self.fail(f"{base}/{key}", f"shape {arr.shape} does not match actions {actions.shape}")
        rewards = rewards.astype(np.float64, copy=False)
        _check_finite_read(self, rewards, f"{base}/rewards")
        _check_finite_read(self, dones, f"{base}/dones")
        if np.any((dones != 0) & (dones != 1)):
            raise self.fail(f"{base}/dones", "values must be 0 or 1")
        dones = dones.astype(np.int64, copy=False)
        if states is None:
            states = np.zeros((n, 0), np.float64)
        else:
            if states.ndim != 2 or states.shape[0] != n:
                raise self.fail(
                    f"{base}/states", f"shape {states.shape} does not match actions {actions.shape}"
                )
            states = states.astype(np.float64, copy=False)
            _check_finite_read(self, states, f"{base}/states")
        return rewards, dones, states

    def _obs_group(self, grp: h5py.Group, base: str, keys: list[str] | None, n: int) -> dict[str, np.ndarray]:
        """The requested keys of the demo's ``obs`` group (default every key, sorted)."""
        obs_grp = self.group(grp, "obs", f"{base}/obs")
        assert obs_grp is not None
        available = sorted(obs_grp.keys())
        wanted = available if keys is None else keys
        if not wanted:
            raise self.fail(f"{base}/obs", "no observation keys")
        for key in wanted:
            if key not in obs_grp:
                raise self.fail(
                    f"{base}/obs/{key}",
                    f"obs key not in the file (available: {', '.join(available) or 'none'})",
                )
        return {key: self._obs(obs_grp, key, f"{base}/obs/{key}", n) for key in wanted}

    def _next_obs_group(
        self, grp: h5py.Group, base: str, obs: dict[str, np.ndarray], n: int
    ) -> tuple[dict[str, np.ndarray], bool]:
        """The demo's ``next_obs`` for the keys of ``obs``, and whether it was derived by shifting ``obs``."""
        next_grp = self.group(grp, "next_obs", f"{base}/next_obs", required=False)
        next_obs: dict[str, np.ndarray] = {}
        for key in obs:
            if next_grp is None:
                next_obs[key] = np.concatenate([obs[key][1:], obs[key][-1:]], axis=0)
                continue
            if key not in next_grp:
                raise self.fail(f"{base}/next_obs/{key}", "missing (present in obs)")
            arr = self._obs(next_grp, key, f"{base}/next_obs/{key}", n)
            if arr.shape != obs[key].shape:
                raise self.fail(
                    f"{base}/next_obs/{key}", f"shape {arr.shape} differs from obs {obs[key].shape}"
                )
            next_obs[key] = arr
        return next_obs, next_grp is None

    def _obs(self, grp: h5py.Group, key: str, field_name: str, n: int) -> np.ndarray:
        arr = self.dataset(grp, key, field_name)
        assert arr is not None
        if arr.ndim < 1 or arr.shape[0] != n:
            raise self.fail(field_name, f"shape {arr.shape} does not match {n} actions")
        _check_finite_read(self, arr, field_name)
        return arr


def _check_finite_read(reader: _Reader, arr: np.ndarray, field_name: str) -> None:
    problem = _nonfinite(arr)
    if problem is not None:
        raise reader.fail(field_name, problem)


def read_robomimic(
    path: str | os.PathLike[str],
    obs_keys: Sequence[str] | None = None,
    filter_key: str | None = None,
) -> RobomimicDataset:
    """Read and validate a robomimic HDF5 dataset (ours or one written by robomimic's tools).

    Args:
        path: The ``.hdf5`` file.
        obs_keys: Observation keys to load (each must exist in every loaded demo); default every key of
            the first demo, sorted, and every other demo must have them.
        filter_key: Restrict to the demos of ``mask/<filter_key>`` (e.g. ``"train"``, ``"better"``).

    Returns:
        The dataset, demos in robomimic's order (by the integer in the name).

    Raises:
        DatasetError: Naming the file and the field, for: missing/empty/non-HDF5/truncated file, missing
            ``data`` group, ``env_args`` or required datasets, length or shape mismatches, NaN/Inf,
            unknown obs or filter key, a mask naming a demo that does not exist.
    """
    return _Reader(path).read(obs_keys, filter_key)
