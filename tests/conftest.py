"""Strict test settings (the diffrax/optimistix habit): x64 on, strict dtype promotion.

Warnings are errors (``filterwarnings = error`` in pyproject.toml). Tests that
want float32 pass the dtype explicitly.
"""

import os

# Two host devices (this machine has two cores), and float64 code without FMA, as
# the CLI sets for float64 work (iapf_jax.cli._set_xla_flags): set before JAX
# starts its backend.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2 --xla_cpu_max_isa=AVX")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
