"""Process set-up: the XLA flags iapf-jax's programs run with, as named profiles (one home for them).

XLA reads ``XLA_FLAGS`` once, when JAX starts its backend (the first
computation), so a profile must be applied before that. The ``iapf`` command,
the Dask workers, the benchmarks and the tests all apply one from here; a
library user who wants what a command gets calls, before any JAX work::

    import iapf_jax as ia
    ia.configure("best", "float64", cache=True, devices="all")  # what `iapf run --planner best` runs with
    ...                                                          # then plan as usual

The profiles (:data:`PROFILES`):

- ``"paper"``: one host device per core (``plan_batch`` splits a batch over
  them); in float64, code generation without FMA (``--xla_cpu_max_isa=AVX``):
  XLA:CPU contracts a*b + c into an FMA in some vector widths and not in others,
  so a run's last bit could depend on the batch it ran in; without FMA a run in
  ``iapf sweep --precision float64`` equals the same run in ``iapf run`` bit for
  bit (docs/performance.md). What ``iapf run``, ``reproduce``, ``sweep`` and
  ``tune`` use.
- ``"best"``: one host device per core, FMA kept in float64, and narrow while
  loops compiled as one kernel each (:data:`SMALL_LOOP_OPTION`): what
  ``iapf run --planner best`` uses. Its answer comes from its batch's own paths,
  checked segment by segment, so the bit-for-bit equality with another batch
  that the no-FMA rule buys is not needed (measured: docs/any-map.md).
- ``"worker"``: one host device (a Dask worker is the unit of parallelism), in
  float64 no FMA, as ``"paper"``; applied over the process's own flags.

float32 work keeps FMA in every profile.
"""

from __future__ import annotations

import dataclasses
import os
import sys

from .programs import enable_compilation_cache, enable_program_store, program_store

__all__ = [
    "PROFILES",
    "SMALL_LOOP_BYTES",
    "SMALL_LOOP_OPTION",
    "Profile",
    "backend_started",
    "configure",
    "hoist_small_loops",
    "xla_flags",
]

# XLA:CPU compiles a while loop whose buffers total less than this many bytes (and that holds no sort,
# custom call or scatter) into one kernel instead of dispatching each of its kernels per iteration; the
# default threshold leaves the portfolio's narrow pools out
# (measured: docs/any-map.md, "Results on the evaluation suite").
SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
SMALL_LOOP_BYTES = 16 << 20
_DEVICES = "--xla_force_host_platform_device_count"
_NO_FMA = ("--xla_cpu_max_isa", "AVX")


@dataclasses.dataclass(frozen=True)
class Profile:
    """A set of XLA flags for a kind of work.

    Attributes:
      host_devices: CPU host devices; None: one per core.
      fma: keep FMA in float64 code (False: ``--xla_cpu_max_isa=AVX`` for float64 work).
      small_loops: the small-while-loop byte threshold to set (None: XLA's default).
      override: replace flags the process already has (a worker's set-up); False keeps a user's own.
    """

    host_devices: int | None = None
    fma: bool = False
    small_loops: int | None = None
    override: bool = False


PROFILES = {
    "paper": Profile(),
    "best": Profile(fma=True, small_loops=SMALL_LOOP_BYTES),
    "worker": Profile(host_devices=1, override=True),
}


def _set(flags: str, name: str, value: str, override: bool) -> str:
    """``flags`` with ``name=value``: replacing the flag's own entries (``override``), else added unless the
    flag is there (the user's own flags kept as they were written)."""
    if override:
        return " ".join([f for f in flags.split() if not f.startswith(name + "=")] + [f"{name}={value}"])
    return flags if name in flags else f"{flags} {name}={value}".strip()


def _with_small_loops(flags: str, threshold: int) -> str:
    """``flags`` with :data:`SMALL_LOOP_OPTION` added to XLA's backend options, unless one is set."""
    if SMALL_LOOP_OPTION in flags:
        return flags
    entry = f"{SMALL_LOOP_OPTION}={threshold}"
    head = "--xla_backend_extra_options="
    parts = flags.split()
    for i, part in enumerate(parts):
        if part.startswith(head):  # the user's own backend options: ours appended
            parts[i] = f"{part},{entry}" if part != head else head + entry
            return " ".join(parts)
    return " ".join(parts + [head + entry])


def xla_flags(profile: str | Profile, precision: str | None, flags: str = "", host_devices: int | None = None) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with the flags of ``profile`` for ``precision`` work added.

    Args:
      profile: a name of :data:`PROFILES`, or a :class:`Profile`.
      precision: ``"float64"``, ``"float32"`` or None (no precision-specific flag).
      flags: the flags there are (the user's own are kept unless the profile overrides).
      host_devices: overrides the profile's device count.
    """
    if isinstance(profile, str) and profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r} (profiles: {', '.join(PROFILES)})")
    p = PROFILES[profile] if isinstance(profile, str) else profile
    devices = host_devices or p.host_devices or os.cpu_count() or 1
    out = _set(flags, _DEVICES, str(devices), p.override)
    if precision == "float64" and not p.fma:
        out = _set(out, *_NO_FMA, p.override)
    if p.small_loops is not None:
        out = _with_small_loops(out, p.small_loops)
    return out


def configure(
    profile: str | Profile = "paper",
    precision: str | None = None,
    host_devices: int | None = None,
    *,
    cache=None,
    devices=None,
    verbose: bool = True,
    strict: bool = True,
) -> str:
    """Sets this process up as the ``iapf`` command does; call it before JAX's first computation.

    One call for a notebook or a script (``ia.configure(cache=True, devices="all", profile="best")``):

    - ``profile`` (and ``precision``): the XLA flags of :data:`PROFILES` (see :func:`xla_flags`);
      ``precision="float64"`` adds the profile's float64 rule (``"paper"``: no FMA, so a run is the same
      bits in any batch); None leaves FMA to XLA (what float32 work wants).
    - ``devices``: ``"all"`` one CPU host device per core (what ``plan_batch`` splits batches over), an
      int that many; None: the profile's (``host_devices`` is the same setting, kept for old callers).
    - ``cache``: True keeps compiled programs on disk (``$IAPF_CACHE_DIR``, else ``~/.cache/iapf-jax``:
      :func:`~iapf_jax.programs.enable_compilation_cache`, with the program store, so that a fresh kernel
      neither traces nor compiles what ran before); a path: that folder; None or False: as it is.
    - ``verbose``: one line on stderr before the first compile of a program (as the ``iapf`` command
      prints), so that a long first call does not look like a hang.

    Returns the ``XLA_FLAGS`` set. Raises RuntimeError when JAX has already started its backend with other
    flags (they no longer take effect: restart the kernel or the process, and call this first); with
    ``strict=False`` it sets them all the same (for a child process to inherit: what the ``iapf`` command
    does when a script calls its ``main`` after JAX work).
    """
    if devices is not None:
        if devices == "all":
            host_devices = os.cpu_count() or 1
        elif isinstance(devices, int) and not isinstance(devices, bool) and devices >= 1:
            host_devices = devices
        else:
            raise ValueError(f'configure: devices must be "all" or a positive int, got {devices!r}')
    flags = xla_flags(profile, precision, os.environ.get("XLA_FLAGS", ""), host_devices)
    if strict and backend_started() and flags != os.environ.get("XLA_FLAGS", ""):
        raise RuntimeError(
            "configure: JAX has already started with other XLA flags "
            f"({os.environ.get('XLA_FLAGS', '') or 'none'}; wanted {flags}); they take effect only before "
            "the first JAX computation: restart the kernel (or process) and call iapf_jax.configure(...) first"
        )
    os.environ["XLA_FLAGS"] = flags
    if cache is not None and cache is not False:
        enable_compilation_cache(None if cache is True else cache, on_compile=_tell if verbose else None)
    elif verbose:
        if program_store() is None:
            enable_program_store(None, on_compile=_tell)
    return flags


def _tell(note: str, estimate_s: float | None) -> None:
    about = f", about {estimate_s:.0f} s" if estimate_s else ""
    print(f"iapf_jax: compiling {note} (once per machine and version{about}) ...", file=sys.stderr, flush=True)


def hoist_small_loops(threshold: int = SMALL_LOOP_BYTES) -> None:
    """Adds :data:`SMALL_LOOP_OPTION` to XLA's backend options in ``XLA_FLAGS`` (before JAX starts its
    backend), unless one is set: a user's own threshold and backend options are kept."""
    os.environ["XLA_FLAGS"] = _with_small_loops(os.environ.get("XLA_FLAGS", ""), threshold)


def backend_started() -> bool:
    """Whether JAX has started its backend in this process (``XLA_FLAGS`` then no longer takes effect)."""
    try:
        from jax._src import xla_bridge  # private: no public way to ask

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):
        return False
