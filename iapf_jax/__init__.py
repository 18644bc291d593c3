"""iapf-jax: the Improved Artificial Potential Field planner (Puriyanto et al.) in JAX.

Plan one path with :func:`plan`, many with :func:`plan_batch`, a parameter
study with :func:`run_sweep`, gains by gradient with :func:`tune`, seeded
random worlds with :func:`generate` and :func:`shortest_path`, and arbitrary
maps with :func:`plan_portfolio`; potentials are pure functions of one position
and forces are their ``-jax.grad``. Every entry point compiles itself (static
options); ``vmap`` and ``jit`` compose with them.

About thirty names live here; the rest are in namespaces, loaded on first use:
``ia.potentials``, ``ia.planner``, ``ia.batch``, ``ia.layout`` (a world's
arrays), ``ia.metrics``, ``ia.sweep``, ``ia.portfolio``, ``ia.shortcut``,
``ia.collision``, ``ia.worlds``, ``ia.shortest``, ``ia.io``, ``ia.plotting``, ``ia.team`` (teams of robots),
``ia.motion_worlds`` (seeded moving and team worlds),
``ia.process`` (XLA flags), ... (:data:`NAMESPACES`). In a notebook, call
``ia.configure(cache=True, devices="all")`` first: what the ``iapf`` command sets up.

Layers (imports go one way): the numerical core -> ``io`` and ``plotting`` -> ``cli``.
"""

import importlib
from typing import TYPE_CHECKING

from ._version import __version__ as __version__

# The public names and the module of each: the one list (tests/test_api.py checks the TYPE_CHECKING block
# below against it). They load on first use (PEP 562), so `import iapf_jax` is cheap and the `iapf`
# command can set up its signal handling and XLA flags before JAX loads.
_EXPORTS = {
    "Env": ".types",
    "Options": ".types",
    "Params": ".types",
    "Problem": ".types",
    "Result": ".types",
    "Status": ".types",
    "make_env": ".layout",
    "pad_env": ".layout",
    "stack_envs": ".layout",
    "potential": ".potentials",
    "register_method": ".potentials",
    "plan": ".planner",
    "plan_path": ".planner",
    "plan_batch": ".batch",
    "Metrics": ".metrics",
    "metric_grad": ".metrics",
    "path_metrics": ".metrics",
    "Grid": ".sweep",
    "Random": ".sweep",
    "SweepSpec": ".sweep",
    "run_sweep": ".sweep",
    "TuneResult": ".tuning",
    "tune": ".tuning",
    "PortfolioOptions": ".portfolio",
    "PortfolioResult": ".portfolio",
    "plan_portfolio": ".portfolio",
    "World": ".worlds",
    "generate": ".worlds",
    "shortest_path": ".shortest",
    "ConfigError": ".io.config",
    "load_config": ".io.config",
    "load_paper_problems": ".io.config",
    "enable_compilation_cache": ".programs",
    "configure": ".process",
}

# Submodules reachable as attributes (``ia.portfolio.score_gains``), loaded on first use.
NAMESPACES = (
    "batch",
    "cache",
    "cluster",
    "collision",
    "io",
    "layout",
    "loops",
    "metrics",
    "motion_worlds",
    "paper",
    "planner",
    "plotting",
    "portfolio",
    "potentials",
    "process",
    "shortcut",
    "shortest",
    "sweep",
    "team",
    "tuning",
    "types",
    "worlds",
)

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    elif name in NAMESPACES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'iapf_jax' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(NAMESPACES))


if TYPE_CHECKING:
    from . import batch as batch
    from . import cache as cache
    from . import cluster as cluster
    from . import collision as collision
    from . import io as io
    from . import layout as layout
    from . import loops as loops
    from . import metrics as metrics
    from . import motion_worlds as motion_worlds
    from . import paper as paper
    from . import planner as planner
    from . import plotting as plotting
    from . import portfolio as portfolio
    from . import potentials as potentials
    from . import process as process
    from . import shortcut as shortcut
    from . import shortest as shortest
    from . import sweep as sweep
    from . import team as team
    from . import tuning as tuning
    from . import types as types
    from . import worlds as worlds
    from .batch import plan_batch as plan_batch
    from .io.config import ConfigError as ConfigError
    from .io.config import load_config as load_config
    from .io.config import load_paper_problems as load_paper_problems
    from .layout import make_env as make_env
    from .layout import pad_env as pad_env
    from .layout import stack_envs as stack_envs
    from .metrics import Metrics as Metrics
    from .metrics import metric_grad as metric_grad
    from .metrics import path_metrics as path_metrics
    from .planner import plan as plan
    from .planner import plan_path as plan_path
    from .portfolio import PortfolioOptions as PortfolioOptions
    from .portfolio import PortfolioResult as PortfolioResult
    from .portfolio import plan_portfolio as plan_portfolio
    from .potentials import potential as potential
    from .potentials import register_method as register_method
    from .process import configure as configure
    from .programs import enable_compilation_cache as enable_compilation_cache
    from .shortest import shortest_path as shortest_path
    from .sweep import Grid as Grid
    from .sweep import Random as Random
    from .sweep import SweepSpec as SweepSpec
    from .sweep import run_sweep as run_sweep
    from .tuning import TuneResult as TuneResult
    from .tuning import tune as tune
    from .types import Env as Env
    from .types import Options as Options
    from .types import Params as Params
    from .types import Problem as Problem
    from .types import Result as Result
    from .types import Status as Status
    from .worlds import World as World
    from .worlds import generate as generate
