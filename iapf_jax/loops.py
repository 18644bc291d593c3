"""Loop kinds: one bounded iteration of a step function, chosen for the transform it must support.

Every kind gives the same final carry, because the step passes a finished
carry through unchanged; they differ in what JAX can do with them:

``"while"``
  ``lax.while_loop`` while ``running(carry)``: stops at the outcome; jit, vmap
  and forward mode only (JAX cannot reverse a while loop).
``"scan"``
  ``lax.scan`` of ``max_steps + 1`` iterations (a run never needs more);
  reverse mode stores every iteration's residuals.
``"checkpointed"``
  an outer scan over blocks of ``checkpoint_block(n)`` iterations, each block
  under ``jax.checkpoint``: reverse mode stores one carry per block plus one
  block's residuals, O(sqrt(max_steps)) memory, for one extra forward pass.
"""

from __future__ import annotations

import math
from typing import Callable, TypeVar

import jax
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir

from .types import Options

__all__ = [
    "C",
    "REVERSE_MODE_ERROR",
    "checkpoint_block",
    "no_reverse_mode",
    "run_loop",
]

C = TypeVar("C")


def checkpoint_block(n_iter: int) -> int:
    """Steps per checkpointed block of the ``"checkpointed"`` loop: ceil(sqrt(n_iter))."""
    return math.isqrt(n_iter - 1) + 1 if n_iter > 1 else 1


def run_loop(body: Callable[[C], C], carry: C, running: Callable[[C], jax.Array], options: Options) -> C:
    """Iterates ``body`` (which passes finished carries through unchanged) in the kind ``options.loop``.

    Args:
      body: ``carry -> carry``.
      carry: the initial loop state (a pytree).
      running: ``carry -> bool array``; used by the while kind only.
      options: static :class:`Options` (``loop`` and ``max_steps``).
    """
    n_iter = options.max_steps + 1
    if options.loop == "while":
        return no_reverse_mode(jax.lax.while_loop(running, body, carry))

    def scan_body(c, _):
        return body(c), None

    if options.loop == "scan":
        return jax.lax.scan(scan_body, carry, None, length=n_iter)[0]
    k = checkpoint_block(n_iter)
    block = jax.checkpoint(lambda c: jax.lax.scan(scan_body, c, None, length=k)[0], prevent_cse=False)
    # ceil(n_iter / k) blocks: the few extra iterations see a finished carry.
    return jax.lax.scan(lambda c, _: (block(c), None), carry, None, length=-(-n_iter // k))[0]


REVERSE_MODE_ERROR = (
    "reverse-mode differentiation (jax.grad, vjp, jacrev) of a run needs a loop JAX can reverse: "
    "pass Options(loop='checkpointed') (or loop='scan'); the default loop='while' supports "
    "jit, vmap and forward mode (jax.jvp, jacfwd) only"
)

# An identity whose forward-mode derivative is the identity and whose transpose
# (the step reverse mode takes) raises REVERSE_MODE_ERROR: JAX's own error for a
# while loop does not say which option to change.
_guard_p = Primitive("iapf_no_reverse_mode")
_guard_p.def_impl(lambda x: x)
_guard_p.def_abstract_eval(lambda x: x)
mlir.register_lowering(_guard_p, mlir.lower_fun(lambda x: x, multiple_results=False))
batching.primitive_batchers[_guard_p] = lambda args, dims: (_guard_p.bind(*args), dims[0])


def _guard_transpose(ct, x):
    raise ValueError(REVERSE_MODE_ERROR)


ad.deflinear2(_guard_p, _guard_transpose)


def no_reverse_mode(tree: C) -> C:
    """``tree`` unchanged; reverse mode through its float leaves raises :data:`REVERSE_MODE_ERROR`."""

    def guard(x):
        if hasattr(x, "dtype") and jax.numpy.issubdtype(x.dtype, jax.numpy.inexact):
            return _guard_p.bind(x)
        return x

    return jax.tree.map(guard, tree)
