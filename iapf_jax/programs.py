"""Compiled programs kept on disk, so that a fresh process neither traces nor compiles what ran before.

The persistent compilation cache (:mod:`iapf_jax.cache`) skips XLA's compile,
but every process still traces and lowers each program again: seconds per
program, 6 of the 8 s of a warm ``iapf run --planner best`` on a 30-disc world
before this store (docs/performance.md, "A fresh process"). :func:`stored_jit`
is ``jax.jit`` with a store: while one is enabled (:func:`enable_program_store`;
the ``iapf`` command, and :func:`iapf_jax.configure` with ``cache=True``), a
top-level call looks its program up by a key of

- the function, its static arguments and its arguments' shapes, dtypes, weak
  types, tree structure and shardings, and ``jax_enable_x64``;
- this process's set-up: the versions of iapf-jax (and a digest of its source
  files, so an edited checkout never reads a stale program), JAX and jaxlib,
  Python, ``XLA_FLAGS``, the backend and its devices, and the CPU (model and
  feature flags: a program compiled for AVX-512 never runs on an AVX2 machine);

and runs the traced and lowered program it finds (a ``jax.export``
serialisation: StableHLO, no native code), else traces it and keeps it. The
compile itself then comes from JAX's persistent compilation cache. The bits
are those of ``jax.jit`` (tested). Inside a trace (``vmap``, ``grad``, a user's
``jit``) a stored function is plain ``jax.jit``.

Why not the compiled executable itself (``jax.experimental.serialize_executable``):
on XLA:CPU (jaxlib 0.10.2) an executable compiled after others in the same
process could come back without some of its kernels ("NOT_FOUND: Function
wrapped_iota not found") when loaded in another process; JAX's own cache,
which reloads with the compile options, did not.

Safety: each file carries a SHA-256 digest of its contents and its full key; a
file that fails either (cut short, a bit flipped, a 0-byte file from a full
disk) is removed with a warning and traced again. The digest guards against
damage, not against a person: JAX's compilation cache beside it holds native
code that is run unchecked, so keep the cache folder one that only you can write.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import hashlib
import inspect
import json
import os
import pickle
import platform
import sys
import time
import types
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
import jaxlib
import numpy as np
from jax.sharding import PartitionSpec as P

from ._version import __version__
from .cache import ENV_DIR, cache_disabled, enable_jax_cache

__all__ = [
    "ProgramStore",
    "enable_compilation_cache",
    "ProgramStoreWarning",
    "compile_note",
    "disable_program_store",
    "enable_program_store",
    "program_store",
    "stored_jit",
    "use_program_store",
]

_MAGIC = b"iapf-jax program 1\n"
_SUFFIX = ".xprog"
_TIMES = "compile-times.json"


class ProgramStoreWarning(UserWarning):
    """A program file that could not be read (it is removed and traced again) or written."""


@dataclasses.dataclass
class ProgramStore:
    """A folder of traced and lowered programs (``jax.export``) and the ones this process has loaded.

    Attributes:
      folder: where the program files live (one per key); None: none kept on disk (the compile message
        and this process's memory only).
      on_compile: called as ``on_compile(note, estimate_s)`` before the first
        compile of this process (``note`` from :func:`compile_note`, ``estimate_s`` the seconds the same
        note's compiles took last time, or None); the ``iapf`` command prints it.
      loaded, compiled: counts of this process (programs read from files, programs traced here).
      compile_s: seconds this process spent tracing, lowering and compiling the programs it traced.
    """

    folder: Path | None
    on_compile: Callable[[str, float | None], None] | None = None
    loaded: int = 0
    compiled: int = 0
    compile_s: float = 0.0
    _memory: dict = dataclasses.field(default_factory=dict, repr=False)
    _context: str | None = dataclasses.field(default=None, repr=False)
    _told: bool = dataclasses.field(default=False, repr=False)

    def context(self) -> str:
        """This process's part of every key (computed once; starts JAX's backend)."""
        if self._context is None:
            self._context = _process_context()
        return self._context

    def path(self, name: str, key: str) -> Path | None:
        if self.folder is None:
            return None
        digest = hashlib.sha256(key.encode()).hexdigest()[:32]
        return self.folder / f"{name.rsplit('.', 1)[-1]}-{digest}{_SUFFIX}"

    def get(self, name: str, key: str, export: Callable):
        """The program of ``key`` (a :class:`_Program`): from memory, else its file, else ``export()`` (a
        ``jax.export.Exported`` and the output tree; kept)."""
        prog = self._memory.get(key)
        if prog is not None:
            return prog
        path = self.path(name, key)
        assert path is not None  # a store with a folder (first_call serves the other kind)
        prog = self._read(path, key)
        if prog is None:
            prog = self._export(path, key, export)
        else:
            self.loaded += 1
        self._memory[key] = prog
        return prog

    def first_call(self, key: str) -> None:
        """Notes ``key`` (a store with no folder): ``on_compile`` before the process's first new one."""
        if key not in self._memory:
            self._memory[key] = None
            self._tell()

    def _tell(self) -> None:
        if not self._told and self.on_compile is not None:
            self._told = True
            note = _NOTE.get()
            self.on_compile(note[0] if note else "iapf-jax's programs", _estimate(self.folder, note))

    def _read(self, path: Path, key: str):
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as err:
            warnings.warn(f"cannot read {path} ({err.strerror or err}); tracing again", ProgramStoreWarning, 3)
            return None
        try:
            entry = _unpack(data)
            if entry["key"] != key:
                raise ValueError("written for another key")
            return _Program(jax.export.deserialize(bytearray(entry["blob"])), entry["out_tree"])
        except Exception as err:  # noqa: BLE001 - any damage: trace again
            warnings.warn(f"damaged program file {path} removed ({err}); tracing again", ProgramStoreWarning, 3)
            path.unlink(missing_ok=True)
            return None

    def _export(self, path: Path, key: str, export: Callable):
        self._tell()
        note = _NOTE.get()
        t = time.perf_counter()
        exported, out_tree = export()
        prog = _Program(exported, out_tree, on_first=self._count(note))
        self.compiled += 1
        try:
            entry = dict(key=key, blob=bytes(exported.serialize()), out_tree=out_tree)
            atomic_write_bytes(path, _pack(entry))
        except OSError as err:
            warnings.warn(f"cannot keep the program in {path} ({err.strerror or err})", ProgramStoreWarning, 3)
        except (ValueError, NotImplementedError, TypeError, pickle.PicklingError):
            pass  # a program JAX cannot serialise: kept in memory only
        seconds = time.perf_counter() - t
        self.compile_s += seconds
        if note is not None:
            note[2][0] += seconds
        return prog

    def _count(self, note):
        """A callback adding a first call's seconds (its compile) to this store's and the note's."""

        def add(seconds: float) -> None:
            self.compile_s += seconds
            if note is not None:
                note[2][0] += seconds

        return add

    def clear_memory(self) -> None:
        """Forgets the programs loaded in this process (the files stay): the next call reads its file."""
        self._memory.clear()


_STORE: list[ProgramStore | None] = [None]  # the process's store (a setting, like jax.config's cache dir)
_ENV_READ = [False]  # whether $IAPF_CACHE_DIR was looked at (at the first call, unless a store was set first)
_NOTE: contextvars.ContextVar = contextvars.ContextVar("iapf_compile_note", default=None)


def enable_program_store(folder, on_compile=None) -> ProgramStore:
    """Keeps the programs of :func:`stored_jit` functions in ``folder`` from now on; returns the store.

    ``folder`` None keeps none on disk: calls are plain ``jax.jit``, and ``on_compile`` is called before the
    first call of a new program (what ``iapf --no-cache`` uses).
    """
    if folder is not None:
        folder = Path(folder).expanduser()
        folder.mkdir(parents=True, exist_ok=True)
    store = ProgramStore(folder, on_compile=on_compile)
    _STORE[0] = store
    _ENV_READ[0] = True
    return store


def enable_compilation_cache(path=None, programs: bool = True, on_compile=None) -> Path:
    """Keeps every compiled program in ``path`` (default: ``$IAPF_CACHE_DIR``, else ``~/.cache/iapf-jax``;
    :func:`iapf_jax.cache.enable_jax_cache`), and with ``programs`` the planner's programs traced and
    lowered in its ``programs`` subfolder (the program store, ``on_compile`` as :func:`enable_program_store`'s):
    a fresh process then neither traces nor compiles them. Call it before the first compilation; returns
    the version folder used.
    """
    folder = enable_jax_cache(path)
    if programs:
        enable_program_store(folder / "programs", on_compile=on_compile)
    return folder


def disable_program_store() -> None:
    """Back to plain ``jax.jit`` for every :func:`stored_jit` function."""
    _STORE[0] = None
    _ENV_READ[0] = True


def use_program_store(store: ProgramStore | None) -> None:
    """Makes ``store`` (one :func:`enable_program_store` returned, or None) the process's store again."""
    _STORE[0] = store
    _ENV_READ[0] = True


def program_store() -> ProgramStore | None:
    """The enabled store, or None."""
    return _STORE[0]


@contextlib.contextmanager
def compile_note(note: str, kind: str | None = None):
    """Names the work inside (e.g. "the best planner for 32 obstacles") for the store's compile message.

    ``kind`` (e.g. "best/float64/32") keys the compile seconds remembered beside the store, which give the
    next cold compile of the same kind its estimate.
    """
    state = (note, kind, [0.0])
    token = _NOTE.set(state)
    try:
        yield
    finally:
        _NOTE.reset(token)
        store = _STORE[0]
        if store is not None and store.folder is not None and kind is not None and state[2][0] > 1.0:
            _remember(store.folder, kind, state[2][0])


def stored_jit(fun=None, *, static_argnames=None, static_argnums=None):
    """``jax.jit(fun, static_argnames=..., static_argnums=...)`` whose programs the enabled store keeps.

    ``fun`` takes no ``*args``/``**kwargs``. The wrapper has ``jax.jit``'s ``lower`` and the plain jitted
    function as ``.jitted``.
    """
    if fun is None:
        return functools.partial(stored_jit, static_argnames=static_argnames, static_argnums=static_argnums)
    jitted = jax.jit(fun, static_argnames=static_argnames, static_argnums=static_argnums)
    sig = inspect.signature(fun)
    names = list(sig.parameters)
    static = set((static_argnames,) if isinstance(static_argnames, str) else static_argnames or ())
    static |= {names[i] for i in ((static_argnums,) if isinstance(static_argnums, int) else static_argnums or ())}
    qualname = f"{fun.__module__}.{fun.__qualname__}"

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if not _ENV_READ[0]:
            _from_environment()
        store = _STORE[0]
        if store is None or not _top_level():
            return jitted(*args, **kwargs)
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        arguments = bound.arguments
        statics = [(k, arguments[k]) for k in names if k in static]
        dynamic = {k: arguments[k] for k in names if k not in static}
        key = _key(store, qualname, statics, dynamic)
        if key is None:  # a static argument without a stable text (a function, an object): no store
            return jitted(*args, **kwargs)
        if store.folder is None:  # nothing kept: jax.jit's own cache, the message before a first call
            store.first_call(key)
            return jitted(*args, **kwargs)
        leaves = jax.tree_util.tree_leaves(dynamic)
        prog = store.get(qualname, key, lambda: _export(fun, statics, dynamic))
        return prog(leaves)

    call.jitted = jitted
    call.lower = jitted.lower
    return call


class _Program:
    """A stored program: its ``jax.export.Exported`` (flat arrays in and out) and output tree.

    ``on_first(seconds)`` (a program traced in this process) is told how long its first call took: its
    XLA compile (the run itself is dispatched asynchronously).
    """

    def __init__(self, exported, out_tree, on_first=None):
        self.out_tree = out_tree
        if exported.nr_devices > 1:  # split over host devices (shard_map): the same devices, the same layout
            from jax._src.sharding_impls import GSPMDSharding  # private: the export's HLO shardings as shardings

            devices = tuple(jax.devices()[: exported.nr_devices])
            rep = jax.sharding.NamedSharding(jax.sharding.Mesh(np.array(devices), ("devices",)), P())

            def put(hlo):
                return rep if hlo is None else GSPMDSharding(devices, hlo)

            self.call = jax.jit(
                exported.call,
                in_shardings=tuple(put(h) for h in exported.in_shardings_hlo),
                out_shardings=[put(h) for h in exported.out_shardings_hlo],  # flat: a list of leaves
            )
        else:
            self.call = jax.jit(exported.call)  # compiled on first use (JAX's persistent cache)
        self.on_first = on_first

    def __call__(self, leaves):
        if self.on_first is None:
            return jax.tree_util.tree_unflatten(self.out_tree, self.call(*leaves))
        t = time.perf_counter()
        out = self.call(*leaves)
        self.on_first(time.perf_counter() - t)
        self.on_first = None
        return jax.tree_util.tree_unflatten(self.out_tree, out)


def _export(fun, statics, dynamic):
    """(``jax.export`` of ``fun`` on the flat leaves of ``dynamic``, statics baked in; its output tree)."""
    leaves, in_tree = jax.tree_util.tree_flatten(dynamic)
    out_tree = []

    def flat(*xs):
        out = fun(**jax.tree_util.tree_unflatten(in_tree, list(xs)), **dict(statics))
        out_leaves, tree = jax.tree_util.tree_flatten(out)
        out_tree.append(tree)
        return out_leaves

    exported = jax.export.export(jax.jit(flat))(*leaves)
    return exported, out_tree[0]


def _top_level() -> bool:
    """Whether no trace is running (a call inside ``vmap``/``grad``/``jit`` is plain ``jax.jit``)."""
    try:
        from jax._src import core  # private: no public way to ask

        return core.trace_ctx.is_top_level()
    except (ImportError, AttributeError):
        return False


def _leaf(x) -> str:
    if isinstance(x, jax.Array):
        return f"{x.dtype.name}{list(x.shape)}{'w' if x.weak_type else ''}|{x.sharding!r}|{x.committed}"
    if isinstance(x, (bool, int, float, complex)):
        return f"py:{type(x).__name__}"
    shape = getattr(x, "shape", None)
    dtype = getattr(x, "dtype", None)
    if shape is None or dtype is None:
        return f"py:{type(x).__name__}"
    return f"np:{dtype.name}{list(shape)}"


class _Unstable(Exception):
    """A static value with no text that names it the same way in every process."""


def _text(v) -> str:
    """A static argument as text that is the same in every process (functions by their import path)."""
    if isinstance(v, (types.FunctionType, types.BuiltinFunctionType)):
        obj = sys.modules.get(v.__module__)
        for part in v.__qualname__.split("."):
            obj = getattr(obj, part, None)
        if obj is not v:  # a lambda, a local function, a function rebound: no stable name
            raise _Unstable
        return f"<fn {v.__module__}.{v.__qualname__}>"
    kind = f"{type(v).__module__}.{type(v).__qualname__}"
    if isinstance(v, tuple) and hasattr(v, "_fields"):
        return f"{kind}({', '.join(f'{f}={_text(getattr(v, f))}' for f in v._fields)})"
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return f"{kind}({', '.join(f'{f.name}={_text(getattr(v, f.name))}' for f in dataclasses.fields(v))})"
    if isinstance(v, (tuple, list)):
        return f"{kind}[{', '.join(_text(x) for x in v)}]"
    if isinstance(v, dict):
        return f"{kind}{{{', '.join(f'{_text(k)}: {_text(x)}' for k, x in sorted(v.items(), key=repr))}}}"
    r = repr(v)
    if " at 0x" in r:  # an object's default repr: its address
        raise _Unstable
    return f"{kind}:{r}"


def _key(store: ProgramStore, qualname: str, statics, dynamic) -> str | None:
    try:
        static_text = "; ".join(f"{k}={_text(v)}" for k, v in statics)
    except _Unstable:
        return None
    leaves, tree = jax.tree_util.tree_flatten(dynamic)
    return "\n".join(
        [
            store.context(),
            qualname,
            f"x64={bool(jax.config.jax_enable_x64)}",  # type: ignore[attr-defined]
            static_text,
            str(tree),
            ";".join(_leaf(x) for x in leaves),
        ]
    )


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    """SHA-256 of the package's own source files (an edited checkout keys its programs anew)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _cpu() -> str:
    """The CPU's model and feature flags (Linux), else what :mod:`platform` says."""
    try:
        with open("/proc/cpuinfo") as f:
            fields = {}
            for line in f:
                if not line.strip():
                    break
                k, _, v = line.partition(":")
                fields[k.strip()] = v.strip()
        return f"{fields.get('model name', '')}|{fields.get('flags', fields.get('Features', ''))}"
    except OSError:
        return f"{platform.machine()}|{platform.processor()}"


def _process_context() -> str:
    devices = [(d.id, d.platform, d.device_kind, d.process_index) for d in jax.devices()]
    client = jax.devices()[0].client
    return "\n".join(
        [
            f"iapf-jax {__version__} {_source_digest()}",
            f"jax {jax.__version__} jaxlib {jaxlib.__version__} python {sys.version}",
            f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')}",
            f"backend {client.platform} {client.platform_version}",
            f"devices {devices}",
            f"cpu {hashlib.sha256(_cpu().encode()).hexdigest()}",
        ]
    )


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """``data`` to ``path`` via a temporary file beside it and a rename: whole or absent (the core layer's own
    copy of ``io.atomic``'s, which it may not import)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _pack(entry: dict) -> bytes:
    body = pickle.dumps(entry, protocol=pickle.HIGHEST_PROTOCOL)
    return _MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body


def _unpack(data: bytes) -> dict:
    head = len(_MAGIC)
    if not data.startswith(_MAGIC) or len(data) < head + 65:
        raise ValueError("not a program file" if data else "empty file")
    digest, body = data[head : head + 64], data[head + 65 :]
    if hashlib.sha256(body).hexdigest().encode() != digest:
        raise ValueError("digest mismatch")
    return pickle.loads(body)


def _times_path(folder: Path) -> Path:
    return folder.parent / _TIMES  # beside the version folders: an upgrade keeps the estimates


def _estimate(folder: Path | None, note) -> float | None:
    if folder is None or note is None or note[1] is None:
        return None
    try:
        return float(json.loads(_times_path(folder).read_text())[note[1]])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _remember(folder: Path, kind: str, seconds: float) -> None:
    path = _times_path(folder)
    try:
        try:
            times = json.loads(path.read_text())
            times = times if isinstance(times, dict) else {}
        except (OSError, ValueError):
            times = {}
        times[kind] = round(seconds, 1)
        atomic_write_bytes(path, json.dumps(times, indent=1, sort_keys=True).encode())
    except OSError:
        pass  # an estimate is a nicety


def _from_environment() -> None:
    """``$IAPF_CACHE_DIR`` set (and ``$IAPF_NO_CACHE`` not): the library keeps its programs there, as the
    ``iapf`` command does (looked at once, at the first call of a stored function, unless a store or the
    command's own set-up came first)."""
    _ENV_READ[0] = True
    if not os.environ.get(ENV_DIR) or cache_disabled():
        return
    try:
        enable_compilation_cache()
    except OSError as err:
        warnings.warn(f"{ENV_DIR}: no compilation cache ({err.strerror or err})", ProgramStoreWarning, 2)
