"""Contact-force MHE (paper IV-C, eqs. 20-23): contact force, surface normal and inclination.

`ContactMhe` is the pure estimator (push samples, solve); `MheWorker` runs it beside the tick.

Wiring it into the pipeline:
- push one node per mocap pose (240 Hz): p_w the pose's position at its stamp, q_wb the EKF's
  attitude at that stamp, thrust_n = ThrustModel.to_newtons(u_lagged) (the online scale and the
  motor lag applied), arm_force_w the arm's force on the vehicle in world (RNEA reaction, its
  weight included; then construct with the chassis mass), v_w only if a velocity measurement is
  wanted (the paper's h has V; on the synthetic data a 5 mm/s velocity did not help);
- solve at any cadence (every node or every few); in sim and replay at a fixed cadence with the
  solution released after a fixed latency, which keeps runs reproducible;
- use a solution while `converged` (the terrestrial controller's gamma, K(gamma), ||F||(gamma))
  and fall back to the nominal surface otherwise; `inclination_rad` is nan without contact;
- `reset()` on a new flight; `set_cone_normal(n)` when the surface is known in advance.
"""

from companion.estimation.mhe.config import MheConfig
from companion.estimation.mhe.estimator import ContactMhe, MheSolution
from companion.estimation.mhe.worker import MheResult, MheSample, MheWorker

__all__ = ["ContactMhe", "MheConfig", "MheResult", "MheSample", "MheSolution", "MheWorker"]
