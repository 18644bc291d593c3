"""A gain portfolio: K gain sets per world in one batch; the shortest collision-free reached path wins.

The batch engine makes trying many gains per map cheap: :func:`plan_portfolio`
runs every world with every gain set of the portfolio, shortcuts the shortest
reached runs' paths and keeps the shortest collision-free polyline per world.
:data:`DEFAULT_PORTFOLIO` was chosen by measurement on a training suite
(``benchmarks/portfolio_train.py``; docs/any-map.md).

Modules, one concept each: ``defaults`` (the default gain sets and run
options), ``options`` (settings and result), ``runs`` (the batch of every world
with every set), ``candidates`` (the stages that make runs' paths into
polylines), ``near`` (each path's near obstacles), ``plan`` (the entry points).
"""

from .candidates import Stages as Stages
from .defaults import DEFAULT_PORTFOLIO as DEFAULT_PORTFOLIO
from .defaults import PORTFOLIO_OPTIONS as PORTFOLIO_OPTIONS
from .defaults import default_gains as default_gains
from .defaults import default_mirror as default_mirror
from .guided import guide_pass as guide_pass
from .guided import plan_guided as plan_guided
from .options import GUIDE as GUIDE
from .options import LED as LED
from .options import PORTFOLIO_MARGIN as PORTFOLIO_MARGIN
from .options import PortfolioBatch as PortfolioBatch
from .options import PortfolioOptions as PortfolioOptions
from .options import PortfolioResult as PortfolioResult
from .plan import plan_portfolio as plan_portfolio
from .plan import score_gains as score_gains

__all__ = [
    "DEFAULT_PORTFOLIO",
    "GUIDE",
    "LED",
    "PORTFOLIO_MARGIN",
    "PORTFOLIO_OPTIONS",
    "PortfolioBatch",
    "PortfolioOptions",
    "PortfolioResult",
    "Stages",
    "default_gains",
    "default_mirror",
    "guide_pass",
    "plan_guided",
    "plan_portfolio",
    "score_gains",
]
