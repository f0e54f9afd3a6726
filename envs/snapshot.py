"""Snapshots of live objects as plain data: what an env (or an actor-side policy) needs to continue exactly.

:func:`capture` turns an object graph (a gymnasium wrapper stack and its task env, the segment wrapper's plan and
trigger state, a Meta-World task, a policy with its noise generator) into a tree of plain values: dicts, lists,
numbers, strings, ``None``, numpy arrays and torch tensors. :func:`restore` writes such a tree back into an object
graph built the same way (the same constructor arguments), so that every later step is bit-identical to the
original's. The tree holds no class or function (only the type tags below), so a checkpoint made of it loads with
``torch.load(weights_only=True)`` and runs no code on loading.

What is captured, per kind of value:

* numpy arrays and numpy / Python scalars, strings, ``None``: the value (arrays copied).
* ``list`` / ``tuple`` / ``dict`` (named tuples included) / ``set`` / ``frozenset``: their items, recursively.
* ``numpy.random.Generator`` / ``RandomState``, ``random.Random``, ``torch.Generator``: the generator's state.
* ``mujoco.MjData``: every array field (integration state, warm start, derived kinematics, actuator and
  sensor values) and the simulation time. MuJoCo documents its integration state (``mjSTATE_INTEGRATION``) as
  what makes ``mj_step`` reproducible; the derived fields are kept too because task code may read them between
  steps. Fields whose size changes with the number of contacts or constraints (``efc_*``, ...) are recomputed by
  the next ``mj_forward`` and restored only where their size matches.
* ``mujoco.MjModel``: the per-element fields that tasks change at reset (body, geom, site, joint, dof,
  actuator, equality and tendon fields, e.g. a goal site's position or Meta-World's mocap weld) and the scalar
  and vector fields of ``opt``; constant bulk data (meshes, textures, height fields, names) is left out.
* objects of mp3rl, gymnasium and Meta-World classes, and of the package that defines the captured object (a
  plugin's env or policy): their instance attributes, recursively. Spaces, env specs,
  renderers, callables and objects of other libraries are skipped: they hold configuration, not episode state.
  A class says what of it is no state with two class attributes: ``snapshot_stateless = True`` (the object is
  configuration and memoised pure functions of it, e.g. a movement primitive bound to its time grid: a fresh one
  computes the same), ``snapshot_skip = frozenset({...})`` (attributes that are caches or scratch buffers, written
  before they are read).

:func:`pack` moves a tree's arrays into one buffer per dtype (what crosses process boundaries and goes into
checkpoints: serialising costs per object), :func:`unpack` gives the tree back bit for bit.

Restoring copies arrays in place where the live object holds an array of the same shape and dtype, so views keep
aliasing what they view (a task's view of ``MjData.qpos``); MuJoCo state is written last, after every Python
attribute, so that it wins over any stale copy of it held elsewhere.
"""

from __future__ import annotations

import inspect
import io
import pickle
import random
from typing import Any

import numpy as np

#: The packages whose objects are always walked into (by the module their class is defined in); :func:`capture` adds
#: the package of the captured object itself and, for an env, of its innermost env (a plugin's env or policy).
WALKED_PACKAGES = ("mp3rl", "gymnasium", "metaworld")
#: Classes of those packages that are never walked into (configuration, or handles to rendering contexts).
_SKIPPED_CLASS_PREFIXES = (
    "gymnasium.spaces.",
    "gymnasium.envs.registration.",
    "gymnasium.envs.mujoco.mujoco_rendering.",
)
#: MjModel fields captured (prefix): per-element data that a task may change at reset.
_MODEL_PREFIXES = ("body_", "geom_", "site_", "jnt_", "dof_", "actuator_", "eq_", "tendon_", "light_", "cam_")

_TAG = "__snapshot__"  # the key of a tagged node: {_TAG: kind, "value": ...}


class SnapshotError(RuntimeError):
    """A snapshot that does not fit the object it is restored into (another task, another env stack)."""


def _tagged(kind: str, value: Any) -> dict[str, Any]:
    return {_TAG: kind, "value": value}


def _package(obj: Any) -> str:
    return (type(obj).__module__ or "").split(".")[0]


def _walked(obj: Any, packages: frozenset[str]) -> bool:
    cls = type(obj)
    module = cls.__module__ or ""
    if module.split(".")[0] not in packages:
        return False
    qualified = f"{module}.{cls.__qualname__}"
    return not qualified.startswith(_SKIPPED_CLASS_PREFIXES) and hasattr(obj, "__dict__")


def _attributes(obj: Any) -> list[tuple[str, Any]]:
    """The instance attributes of a walked object that are state (``snapshot_stateless`` / ``snapshot_skip``)."""
    if getattr(type(obj), "snapshot_stateless", False):
        return []
    skip = getattr(type(obj), "snapshot_skip", frozenset())
    return [(k, v) for k, v in vars(obj).items() if k not in skip and _keep(v)]


# ------------------------------------------------------------------------------------------------------- capture


def capture(obj: Any, packer: Packer | None = None) -> Any:
    """The plain-data snapshot of ``obj`` (see the module docstring). Objects reached twice are captured once:
    the second place holds a reference to the first. With ``packer``, the arrays go to it instead of into the tree
    (the tree holds their slots): :meth:`Packer.pack` then makes the packed snapshot of what was captured."""
    roots = {_package(obj), _package(getattr(obj, "unwrapped", obj))} - {"builtins", ""}
    return _Capture(frozenset(WALKED_PACKAGES) | roots, packer).value(obj, "")


class _Capture:
    def __init__(self, packages: frozenset[str], packer: Packer | None) -> None:
        self.packages = packages
        self.packer = packer
        self.paths: dict[int, str] = {}  # id(object) -> path of its first capture
        self.keep: list[Any] = []  # keeps captured objects alive so that their ids stay unique

    def leaf(self, value: Any) -> Any:
        """A numpy array or scalar, or a tensor that is already the snapshot's own copy: its slot in the packer, or
        (without one) a copy of it."""
        if self.packer is not None:
            return self.packer.add(value)
        return value.copy() if isinstance(value, (np.ndarray, np.generic)) else value

    def plain(self, value: Any) -> Any:
        """A library's state in plain containers (``RandomState.get_state`` holds an array), its arrays as leaves."""
        if isinstance(value, dict):
            return {k: self.plain(v) for k, v in value.items()}
        if isinstance(value, (np.ndarray, np.generic)):
            return self.leaf(value)
        return value

    def value(self, obj: Any, path: str) -> Any:
        if obj is None or isinstance(obj, (bool, int, float, str, bytes, complex)):
            return obj
        if isinstance(obj, (np.ndarray, np.generic)):
            return self.leaf(obj)
        module = type(obj).__module__ or ""
        if module.startswith("torch"):
            return self.torch_value(obj)
        if module.startswith("mujoco"):
            if id(obj) in self.paths:  # a task's second handle on its MjData / MjModel
                return _tagged("ref", self.paths[id(obj)])
            self.paths[id(obj)] = path
            self.keep.append(obj)
            return self.mujoco_value(obj)
        if isinstance(obj, np.random.Generator):
            return _tagged("generator", self.plain(obj.bit_generator.state))
        if isinstance(obj, np.random.RandomState):
            return _tagged("random_state", self.plain(obj.get_state(legacy=False)))
        if isinstance(obj, random.Random):
            return _tagged("python_random", _plain_tuple(obj.getstate()))
        if isinstance(obj, dict):
            return _tagged("dict", [(k, self.value(v, f"{path}[{k!r}]")) for k, v in obj.items() if _keep(v)])
        if isinstance(obj, (list, tuple)):
            items = [self.value(v, f"{path}[{i}]") for i, v in enumerate(obj)]
            return _tagged("list" if isinstance(obj, list) else "tuple", items)
        if isinstance(obj, (set, frozenset)):
            items = [self.value(v, f"{path}{{}}") for v in sorted(obj, key=repr)]
            return _tagged("set" if isinstance(obj, set) else "frozenset", items)
        if _walked(obj, self.packages):
            if id(obj) in self.paths:
                return _tagged("ref", self.paths[id(obj)])
            self.paths[id(obj)] = path
            self.keep.append(obj)
            attrs = {k: self.value(v, f"{path}.{k}") for k, v in _attributes(obj)}
            return _tagged("object", attrs)
        return _tagged("skipped", type(obj).__qualname__)

    def torch_value(self, obj: Any) -> Any:
        import torch

        if isinstance(obj, torch.Generator):
            return _tagged("torch_generator", self.leaf(obj.get_state()))
        if isinstance(obj, torch.Tensor):
            return self.leaf(obj.detach().clone())
        if isinstance(obj, torch.nn.Module):
            return _tagged("torch_module", {k: self.leaf(v.detach().clone()) for k, v in obj.state_dict().items()})
        return _tagged("skipped", type(obj).__qualname__)

    def mujoco_value(self, obj: Any) -> Any:
        import mujoco

        if isinstance(obj, mujoco.MjData):
            fields = {name: self.leaf(value) for name, value in _array_fields(obj)}
            return _tagged("mjdata", {"time": float(obj.time), "fields": fields})
        if isinstance(obj, mujoco.MjModel):
            fields = {name: self.leaf(value) for name, value in _array_fields(obj) if name.startswith(_MODEL_PREFIXES)}
            opt = {name: self.plain(value) for name, value in _option_fields(obj.opt)}
            return _tagged("mjmodel", {"fields": fields, "opt": opt})
        return _tagged("skipped", type(obj).__qualname__)


def _keep(value: Any) -> bool:
    """Whether an attribute is captured at all: functions, methods, classes and modules are code, not state."""
    return not (
        inspect.isroutine(value) or inspect.isclass(value) or inspect.ismodule(value) or isinstance(value, np.ufunc)
    )


def _plain_tuple(value: Any) -> Any:
    return [_plain_tuple(v) for v in value] if isinstance(value, tuple) else value


_ARRAY_FIELDS: dict[tuple[type, int], tuple[str, ...]] = {}


def _array_fields(obj: Any) -> list[tuple[str, np.ndarray]]:
    """``(name, array)`` of every numpy-array attribute of a MuJoCo struct (the names cached per type)."""
    key = (type(obj), 0)
    names = _ARRAY_FIELDS.get(key)
    if names is None:
        names = tuple(n for n in dir(obj) if not n.startswith("_") and isinstance(getattr(obj, n, None), np.ndarray))
        _ARRAY_FIELDS[key] = names
    return [(n, getattr(obj, n)) for n in names]


def _option_fields(opt: Any) -> list[tuple[str, Any]]:
    out = []
    for name in dir(opt):
        if name.startswith("_"):
            continue
        value = getattr(opt, name)
        if isinstance(value, (np.ndarray, int, float)) and not isinstance(value, bool):
            out.append((name, value))
    return out


# ------------------------------------------------------------------------------------------------------- restore


def restore(obj: Any, snapshot: Any) -> None:
    """Write ``snapshot`` (from :func:`capture` of an object built the same way) into ``obj`` in place.

    Raises:
        SnapshotError: the snapshot does not fit (another kind of object, an attribute holding an object that the
            live object lacks, an array of another shape where it must be copied in place).
    """
    job = _Restore()
    result = job.value(obj, snapshot, "")
    if result is not obj:
        raise SnapshotError(f"the snapshot of a {_kind(snapshot)} cannot be restored into a {type(obj).__name__}")
    for apply in job.mujoco_last:
        apply()


def _kind(node: Any) -> str:
    return node.get(_TAG, "value") if isinstance(node, dict) else type(node).__name__


class _Restore:
    def __init__(self) -> None:
        self.mujoco_last: list[Any] = []

    def value(self, live: Any, node: Any, path: str) -> Any:
        """The value the attribute at ``path`` takes: ``live`` itself, updated in place where it can be, or a
        new plain value."""
        if isinstance(node, np.ndarray):
            if (
                isinstance(live, np.ndarray)
                and live.shape == node.shape
                and live.dtype == node.dtype
                and live.flags.writeable
            ):
                np.copyto(live, node)
                return live
            return node.copy()
        if not isinstance(node, dict) or _TAG not in node:
            if type(node).__module__.startswith("torch"):
                return self.tensor(live, node)
            return node.copy() if isinstance(node, np.generic) else node
        kind, value = node[_TAG], node["value"]
        if kind == "skipped" or kind == "ref":
            return live
        if kind == "generator":
            gen = live if isinstance(live, np.random.Generator) else _new_generator(value, path)
            gen.bit_generator.state = value
            return gen
        if kind == "random_state":
            state = live if isinstance(live, np.random.RandomState) else np.random.RandomState()
            state.set_state(value)
            return state
        if kind == "python_random":
            rng = live if isinstance(live, random.Random) else random.Random()
            rng.setstate(_as_tuple(value))
            return rng
        if kind == "torch_generator":
            import torch

            gen = live if isinstance(live, torch.Generator) else torch.Generator()
            gen.set_state(value)
            return gen
        if kind == "torch_module":
            if live is None:
                raise SnapshotError(f"{path}: a torch module is missing from the live object")
            live.load_state_dict(value)
            return live
        if kind == "dict":
            return self.mapping(live, value, path)
        if kind in ("list", "tuple"):
            return self.sequence(live, kind, value, path)
        if kind in ("set", "frozenset"):
            items = [self.value(None, v, f"{path}{{}}") for v in value]
            if kind == "set" and isinstance(live, set):
                live.clear()
                live.update(items)
                return live
            return set(items) if kind == "set" else frozenset(items)
        if kind == "object":
            return self.object(live, value, path)
        if kind == "mjdata":
            self.mujoco_last.append(lambda: _restore_mjdata(live, value, path))
            return live
        if kind == "mjmodel":
            self.mujoco_last.insert(0, lambda: _restore_mjmodel(live, value, path))
            return live
        raise SnapshotError(f"{path}: unknown snapshot node {kind!r}")

    def tensor(self, live: Any, node: Any) -> Any:
        import torch

        if isinstance(live, torch.Tensor) and live.shape == node.shape and live.dtype == node.dtype:
            with torch.no_grad():
                live.copy_(node)
            return live
        return node.clone()

    def mapping(self, live: Any, items: list, path: str) -> Any:
        target = live if isinstance(live, dict) else {}
        for key, node in items:
            new = self.value(target.get(key), node, f"{path}[{key!r}]")
            if key not in target or target[key] is not new:
                target[key] = new
        return target

    def sequence(self, live: Any, kind: str, items: list, path: str) -> Any:
        same = isinstance(live, (list, tuple)) and len(live) == len(items)
        values = [self.value(live[i] if same else None, node, f"{path}[{i}]") for i, node in enumerate(items)]
        if kind == "list":
            if isinstance(live, list) and same:
                live[:] = values
                return live
            return values
        if same and isinstance(live, tuple):
            if all(a is b for a, b in zip(live, values)):
                return live
            return type(live)(*values) if hasattr(live, "_fields") else tuple(values)
        return tuple(values)

    def object(self, live: Any, attrs: dict[str, Any], path: str) -> Any:
        if live is None or not hasattr(live, "__dict__"):
            raise SnapshotError(f"{path}: the snapshot holds an object where the live env has {live!r}")
        state = vars(live)
        for name, node in attrs.items():
            current = state.get(name)
            new = self.value(current, node, f"{path}.{name}")
            if name not in state or current is not new:
                object.__setattr__(live, name, new)  # frozen dataclasses too
        return live


def _new_generator(state: dict[str, Any], path: str) -> np.random.Generator:
    name = state.get("bit_generator")
    bit_generator = getattr(np.random, str(name), None)
    if not (isinstance(bit_generator, type) and issubclass(bit_generator, np.random.BitGenerator)):
        raise SnapshotError(f"{path}: unknown numpy bit generator {name!r}")
    return np.random.Generator(bit_generator())


def _as_tuple(value: Any) -> Any:
    return tuple(_as_tuple(v) for v in value) if isinstance(value, list) else value


def _restore_mjdata(data: Any, value: dict[str, Any], path: str) -> None:
    if data is None:
        raise SnapshotError(f"{path}: MuJoCo data is missing from the live env")
    for name, array in value["fields"].items():
        live = getattr(data, name, None)
        if isinstance(live, np.ndarray) and live.shape == array.shape:
            live[...] = array
    data.time = value["time"]


def _restore_mjmodel(model: Any, value: dict[str, Any], path: str) -> None:
    if model is None:
        raise SnapshotError(f"{path}: the MuJoCo model is missing from the live env")
    for name, array in value["fields"].items():
        live = getattr(model, name, None)
        if not (isinstance(live, np.ndarray) and live.shape == array.shape):
            raise SnapshotError(f"{path}.{name}: the MuJoCo model differs (another scene?)")
        live[...] = array
    for name, field in value["opt"].items():
        current = getattr(model.opt, name)
        if isinstance(current, np.ndarray):
            current[...] = field
        else:
            setattr(model.opt, name, field)


# ---------------------------------------------------------------------------------------------- pack / unpack


#: What a ``replace`` function of :func:`map_tree` returns for a node it leaves to the walk.
DESCEND = object()


def map_tree(node: Any, replace: Any) -> Any:
    """``node`` (plain data: dicts, lists, tuples and leaves) rebuilt with every node for which ``replace(node)``
    returns a value other than :data:`DESCEND` replaced by that value; the items of the other dicts, lists and
    tuples are mapped the same way, the other leaves kept."""
    out = replace(node)
    if out is not DESCEND:
        return out
    if isinstance(node, dict):
        return {k: map_tree(v, replace) for k, v in node.items()}
    if isinstance(node, list):
        return [map_tree(v, replace) for v in node]
    if isinstance(node, tuple):
        return tuple(map_tree(v, replace) for v in node)
    return node


def _packable(array: np.ndarray) -> bool:
    return array.dtype.kind in "biufc" and array.dtype.fields is None


class _NotPlainData(TypeError):
    pass


class _PlainDataPickler(pickle.Pickler):
    """Pickles builtin containers and values only (the C pickler, fast; ``complex`` is the one global it names)."""

    def reducer_override(self, obj: Any) -> Any:
        # called for every object the pickler has no opcode of its own for (the class ``complex`` too, which a
        # complex number's reduction names)
        if obj is complex or type(obj) is complex:
            return NotImplemented
        raise _NotPlainData(type(obj).__qualname__)


class _PlainDataUnpickler(pickle.Unpickler):
    """Builds builtin containers and values only: it resolves no global but ``builtins.complex``, so loading runs no
    code (the restriction the Python documentation gives for unpickling data that is not trusted)."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("builtins", "complex"):
            return complex
        raise SnapshotError(f"a packed snapshot's tree names {module}.{name}; refused without loading it")


class Packer:
    """Collects a snapshot's leaves while it is captured (``capture(obj, packer)``): numeric numpy arrays into one
    buffer per dtype, other leaves (tensors, numpy scalars) into a list; the tree left holds slots and builtin
    values only and is pickled into bytes.

    Why: an env's snapshot holds hundreds of small arrays (the MjData and MjModel fields) in thousands of nodes, and
    serialising it (Ray's transfer of a worker's state after every batch, ``torch.save`` of a checkpoint, whose
    pickler calls back into Python for every object) costs per object; a few buffers and one bytes object cost
    about as much as their bytes. Arrays are not copied when added: :meth:`pack` copies them, so call it before
    the captured objects change.
    """

    def __init__(self) -> None:
        self.arrays: list[np.ndarray] = []
        self.values: list[Any] = []

    def add(self, value: Any) -> Any:
        """The slot that stands for ``value`` (a numpy array or scalar, or a tensor the caller copied) in the tree."""
        if isinstance(value, np.ndarray) and _packable(value):
            self.arrays.append(value)
            return _tagged("packed_array", len(self.arrays) - 1)
        self.values.append(value.copy() if isinstance(value, np.ndarray) else value)
        return _tagged("packed_value", len(self.values) - 1)

    def pack(self, tree: Any) -> dict[str, Any]:
        """The packed snapshot of ``tree`` (holding this packer's slots): ``{"__snapshot__": "packed", "tree":
        bytes, "values": [leaf], "dtypes": [str], "buffers": [1-d array per dtype], "dtype_index": int16[A],
        "ndim": int8[A], "dims": int64[sum of ndim]}`` for the A arrays added, in order (each array's elements
        follow the previous one's of its dtype, in C order). A tree holding other than builtin values (an object
        the caller put there) is kept as it is instead of as bytes. :func:`unpack` turns it back into the tree.
        The packer is empty afterwards."""
        arrays, values, self.arrays, self.values = self.arrays, self.values, [], []
        dtypes = sorted({a.dtype.str for a in arrays})
        code = {d: i for i, d in enumerate(dtypes)}
        index = [code[a.dtype.str] for a in arrays]
        buffers = [np.concatenate([a.ravel() for a, i in zip(arrays, index) if i == c]) for c in range(len(dtypes))]
        stream = io.BytesIO()
        try:
            _PlainDataPickler(stream, protocol=5).dump(tree)
            encoded: Any = stream.getvalue()
        except _NotPlainData:
            encoded = tree
        return {
            _TAG: "packed",
            "tree": encoded,
            "values": values,
            "dtypes": dtypes,
            "buffers": buffers,
            "dtype_index": np.array(index, np.int16),
            "ndim": np.array([a.ndim for a in arrays], np.int8),
            "dims": np.array([d for a in arrays for d in a.shape], np.int64),
        }


def pack(tree: Any) -> dict[str, Any]:
    """``tree`` (plain data, e.g. from :func:`capture`) packed (see :class:`Packer`); :func:`unpack` gives back the
    same tree, its arrays bit for bit."""
    packer = Packer()

    def leaf(node: Any) -> Any:
        if isinstance(node, (np.ndarray, np.generic)) or type(node).__module__.startswith("torch"):
            return packer.add(node.clone() if hasattr(node, "clone") else node)
        return DESCEND

    return packer.pack(map_tree(tree, leaf))


def is_packed(node: Any) -> bool:
    """Whether ``node`` is a packed snapshot (:meth:`Packer.pack`, :func:`pack`)."""
    return isinstance(node, dict) and node.get(_TAG) == "packed"


def unpack(packed: dict[str, Any]) -> Any:
    """The tree a packed snapshot stands for: each array and tensor a new (writable) copy of what was packed."""
    if not is_packed(packed):
        raise SnapshotError(f"not a packed snapshot (a {_kind(packed)})")
    buffers = [np.asarray(b, dtype=np.dtype(d)) for d, b in zip(packed["dtypes"], packed["buffers"])]
    dims = packed["dims"].tolist()
    arrays, offsets, d = [], [0] * len(buffers), 0
    for code, ndim in zip(packed["dtype_index"].tolist(), packed["ndim"].tolist()):
        shape = tuple(dims[d : d + ndim])
        d += ndim
        count = int(np.prod(shape, dtype=np.int64))
        arrays.append(buffers[code][offsets[code] : offsets[code] + count].reshape(shape).copy())
        offsets[code] += count
    if offsets != [b.size for b in buffers] or d != len(dims):
        raise SnapshotError("a packed snapshot whose buffers do not match its arrays' shapes")
    values = [_copied(v) for v in packed["values"]]
    tree = packed["tree"]
    if isinstance(tree, bytes):
        tree = _PlainDataUnpickler(io.BytesIO(tree)).load()

    def slot(node: Any) -> Any:
        kind = node.get(_TAG) if isinstance(node, dict) else None
        if kind == "packed_array":
            return arrays[node["value"]]
        if kind == "packed_value":
            return values[node["value"]]
        return DESCEND

    return map_tree(tree, slot)


def _copied(value: Any) -> Any:
    """A copy of a tensor or numpy array (unpacking the same packed snapshot twice gives two independent trees)."""
    if isinstance(value, np.ndarray):
        return value.copy()
    return value.clone() if hasattr(value, "clone") else value


def snapshot_nbytes(snapshot: Any) -> int:
    """Bytes of the arrays and tensors in a snapshot (its size on disk, about)."""
    if isinstance(snapshot, np.ndarray):
        return int(snapshot.nbytes)
    if type(snapshot).__module__.startswith("torch") and hasattr(snapshot, "element_size"):
        return int(snapshot.element_size() * snapshot.nelement())
    if isinstance(snapshot, dict):
        return sum(snapshot_nbytes(v) for v in snapshot.values())
    if isinstance(snapshot, (list, tuple)):
        return sum(snapshot_nbytes(v) for v in snapshot)
    return 0


__all__ = [
    "DESCEND",
    "Packer",
    "SnapshotError",
    "capture",
    "is_packed",
    "map_tree",
    "pack",
    "restore",
    "snapshot_nbytes",
    "unpack",
]
