"""Configs shipped with iapf-jax as package data (``iapf_jax.configs``): ``paper/`` holds E1-E6."""
