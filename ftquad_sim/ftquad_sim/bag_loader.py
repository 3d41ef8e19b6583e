"""Deprecated import path: the bag tools moved to :mod:`ftquad_msgs_py.bag` (``ftquad_msgs_py.bag.loader``).

``from ftquad_sim.bag_loader import load_bag`` keeps working (it was documented); new code should
use ``from ftquad_msgs_py.bag.loader import load_bag``.
"""

import warnings

from ftquad_msgs_py.bag.loader import *  # noqa: F401,F403
from ftquad_msgs_py.bag.loader import Bag, BagError, load_bag  # noqa: F401

warnings.warn("ftquad_sim.bag_loader moved to ftquad_msgs_py.bag.loader", DeprecationWarning, stacklevel=2)
