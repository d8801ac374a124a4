"""Contact-force MHE (paper IV-C, eqs. 20-23): contact force, surface normal and inclination.

`ContactMhe` is the pure estimator (push samples, solve); `MheWorker` runs it beside the tick.
"""

from companion.estimation.mhe.config import MheConfig
from companion.estimation.mhe.estimator import ContactMhe, MheSolution
from companion.estimation.mhe.worker import MheResult, MheSample, MheWorker

__all__ = ["ContactMhe", "MheConfig", "MheResult", "MheSample", "MheSolution", "MheWorker"]
