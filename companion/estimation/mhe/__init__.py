"""Contact-force MHE (paper IV-C, eqs. 20-23): contact force, surface normal and inclination.

`ContactMhe` is the pure estimator (push samples, solve); `MheWorker` runs it beside the tick.
"""

from companion.estimation.mhe.config import MheConfig
from companion.estimation.mhe.estimator import ContactMhe, MheSolution

__all__ = ["ContactMhe", "MheConfig", "MheSolution"]
