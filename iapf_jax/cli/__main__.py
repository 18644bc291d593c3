"""``python -m iapf_jax.cli``: the ``iapf`` command."""

import sys

from . import main

sys.exit(main())
