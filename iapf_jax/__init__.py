"""iapf-jax: the Improved Artificial Potential Field planner (Puriyanto et al.) in JAX.

Plan one path with :func:`plan`, many with :func:`plan_batch`; potentials are
pure functions of one position and forces are their ``-jax.grad``.
"""

from .batch import plan_batch as plan_batch
from .config import ConfigError as ConfigError
from .config import Problem as Problem
from .config import dump_config as dump_config
from .config import load_config as load_config
from .config import problem_from_dict as problem_from_dict
from .metrics import Metrics as Metrics
from .metrics import Smoothing as Smoothing
from .metrics import metric_grad as metric_grad
from .metrics import path_metrics as path_metrics
from .planner import force_terms as force_terms
from .planner import heading as heading
from .planner import plan as plan
from .potentials import adaptive_gains as adaptive_gains
from .potentials import attractive_potential as attractive_potential
from .potentials import iapf_potential as iapf_potential
from .potentials import iapf_repulsive_force_eq22 as iapf_repulsive_force_eq22
from .potentials import iapf_repulsive_potential as iapf_repulsive_potential
from .potentials import tapf_potential as tapf_potential
from .potentials import tapf_repulsive_potential as tapf_repulsive_potential
from .sweep import SweepError as SweepError
from .sweep import SweepSpec as SweepSpec
from .sweep import parse_random as parse_random
from .sweep import parse_set as parse_set
from .sweep import sweep as sweep
from .tune import TuneResult as TuneResult
from .types import Env as Env
from .types import Options as Options
from .types import Params as Params
from .types import Result as Result
from .types import Status as Status
from .types import make_env as make_env

__version__ = "0.1.0"
