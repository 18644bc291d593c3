"""iapf-jax: the Improved Artificial Potential Field planner (Puriyanto et al.) in JAX.

Plan one path with :func:`plan`, many with :func:`plan_batch`; potentials are
pure functions of one position and forces are their ``-jax.grad``.
"""

from .batch import plan_batch
from .config import ConfigError
from .config import Problem
from .config import dump_config
from .config import load_config
from .config import problem_from_dict
from .planner import force_terms
from .planner import heading
from .planner import plan
from .potentials import adaptive_gains
from .potentials import attractive_potential
from .potentials import iapf_potential
from .potentials import iapf_repulsive_force_eq22
from .potentials import iapf_repulsive_potential
from .potentials import tapf_potential
from .potentials import tapf_repulsive_potential
from .types import Env
from .types import Options
from .types import Params
from .types import Result
from .types import Status
from .types import make_env

__version__ = "0.1.0"
