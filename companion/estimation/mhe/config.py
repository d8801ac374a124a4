"""Parameters of the contact-force MHE (paper IV-C, eqs. 20-23) and of its inclination output."""

from __future__ import annotations

from companion.config.schema import config, param


@config
class MheConfig:
    """Contact-force moving-horizon estimator. Noise defaults: the realism profile
    (shared/design/sim-profile.md) as the companion sees it after its EKF and thrust model."""

    horizon: int = param(20, "", 2, 200, "N of eq. 23: process steps in the window (N+1 nodes)")
    solver: str = param("qp", "", choices=("qp", "nlp"),
                        desc="qp: the structured QP (u measured, linearised input noise, qrqp); "
                        "nlp: the paper's nonlinear form with u estimated (ipopt)")
    mocap_pos_std_m: float = param(0.0002, "m", 1e-6, 0.1,
                                   "position measurement noise (mocap 0.2 mm)")
    vel_std_mps: float = param(0.005, "m/s", 1e-5, 1.0,
                               "velocity measurement noise, when a velocity is pushed")
    accel_std_mps2: float = param(0.05, "m/s^2", 1e-4, 10.0,
                                  "isotropic unmodelled acceleration (drag, disturbance, model)")
    thrust_std_frac: float = param(0.005, "", 0.0, 0.2,
                                   "thrust magnitude noise, fraction of the thrust (after the "
                                   "online scale)")
    tilt_std_rad: float = param(0.0015, "rad", 0.0, 0.1,
                                "thrust-axis direction noise (EKF attitude error)")
    force_rw_n_per_sqrt_s: float = param(0.5, "N/sqrt(s)", 1e-4, 100.0,
                                         "random walk of the contact force (eq. 21: F constant "
                                         "within the horizon up to this noise)")
    init_force_std_n: float = param(10.0, "N", 0.01, 1000.0, "prior std of F at start/reset")
    init_vel_std_mps: float = param(0.5, "m/s", 1e-4, 10.0, "prior std of v at start/reset")
    noise_bound_sigma: float = param(6.0, "", 0.0, 100.0,
                                     "bounded noise: |whitened w|, |v| <= this many sigma "
                                     "(0 = unbounded)")
    force_bound_n: float = param(200.0, "N", 1.0, 1e4, "box on each force component")
    friction_cone: bool = param(True, "", desc="constrain F to the friction cone about the "
                                "current normal estimate (F.n >= 0: never pulls)")
    mu_cone: float = param(0.6, "", 0.05, 5.0,
                           "friction coefficient of the cone (a 3-sided pyramid circumscribes "
                           "it: up to 2 mu at its edges)")
    cone_stride: int = param(0, "", 0, 200,
                             "the cone on every this many nodes and the newest (0: N/2, i.e. the "
                             "newest, middle and oldest): F moves little per step, and more "
                             "cone nodes make qrqp fail at a lost contact's degenerate apex")
    cone_release_sigma: float = param(5.0, "", 1.0, 100.0,
                                      "drop the cone when the unconstrained estimate lies this "
                                      "many sigma outside it (a contact on another surface)")
    cone_release_s: float = param(0.3, "s", 0.0, 10.0,
                                  "... for this long (shorter: the filter's overshoot when a "
                                  "contact ends)")
    normal_model: str = param("wheels", "", choices=("wheels", "force"),
                              desc="wheels: normal = the force with the axle (y_b) and rolling-"
                              "friction components removed; force: the force direction (paper)")
    mu_roll: float = param(0.03, "", 0.0, 0.5, "nominal rolling friction, removed by 'wheels'")
    mu_roll_spread: float = param(0.3, "", 0.0, 1.0,
                                  "relative uncertainty of mu_roll (sim profile: +-30 %)")
    kinematic_floor_rad: float = param(10.0, "rad", 0.0, 10.0,
                                       "'wheels': error floor of the rolling-direction reading "
                                       "of the normal (axle offset, bumps); large = force only")
    surface_avg_s: float = param(1.0, "s", 0.0, 100.0,
                                 "the surface estimate averages the normal over this long while "
                                 "the contact holds (a plane does not move; 0 = no averaging)")
    geometry: bool = param(True, "", desc="fuse the plane of the contact's mocap positions and "
                           "axle directions with the force's normal (an addition to the paper: "
                           "geometry.py)")
    axle_std_rad: float = param(0.005, "rad", 1e-5, 1.0,
                                "geometry: error of the axle direction y_b (EKF attitude, slow: "
                                "all readings of a contact count as one)")
    geom_floor_rad: float = param(0.001, "rad", 0.0, 1.0,
                                  "geometry: error floor of the fitted normal (flatness, axle "
                                  "offset from the tracked origin)")
    geom_min_points: int = param(12, "", 3, 100000, "geometry: fewest points for a fit")
    geom_min_force_n: float = param(8.0, "N", 0.0, 1000.0,
                                    "geometry: points only while pressing this hard (on a "
                                    "wall at 5 N a wheel was still ~1 mm off it)")
    geom_min_step_m: float = param(0.001, "m", 0.0, 1.0,
                                   "geometry: a point per this much motion (standing still "
                                   "adds none)")
    geom_min_span_m: float = param(0.01, "m", 0.0, 10.0,
                                   "geometry: shortest path (main direction) for a fit")
    geom_reject_sigma: float = param(4.0, "", 1.0, 100.0,
                                     "geometry: drop points farther from the plane than this "
                                     "many robust sigma (a wheel lifting)")
    geom_gap_s: float = param(0.5, "s", 0.0, 100.0,
                              "geometry: a contact resuming after this long without starts a "
                              "new plane")
    thrust_bias_frac: float = param(0.01, "", 0.0, 0.5,
                                    "geometry: thrust-scale error left by the online "
                                    "calibration, as the force's normal's error in the fusion")
    force_floor_rad: float = param(0.01, "rad", 0.0, 1.0,
                                   "geometry: error floor of the force's normal in the fusion "
                                   "(friction not modelled: the pen's drag)")
    roll_speed_eps_mps: float = param(0.01, "m/s", 1e-4, 1.0,
                                      "speed over which the rolling friction's sign is smoothed")
    contact_force_min_n: float = param(1.5, "N", 0.0, 100.0,
                                       "normal force below which there is no contact estimate")
    confidence_std_rad: float = param(0.05, "rad", 1e-4, 1.0,
                                      "inclination std at which the confidence reaches 0")
    converged_std_rad: float = param(0.026, "rad", 1e-4, 1.0,
                                     "inclination std below which the estimate may converge")
    converged_hold_s: float = param(0.05, "s", 0.0, 5.0,
                                    "time the contact and std conditions must hold to converge")
    fast_path: bool = param(True, "", desc="solve the unconstrained window exactly (an RTS pass "
                            "over the arrival filter: smoother.py) and run the QP only when that "
                            "violates a constraint (the QP is convex: otherwise it is the "
                            "optimum); qp form only")
    max_iter: int = param(50, "", 1, 10000, "solver iteration limit")
    deadline_s: float = param(0.008, "s", 1e-4, 1.0, "worker: a solve longer than this is late")
    max_age_s: float = param(0.1, "s", 1e-3, 10.0,
                             "worker: the last good solution ages out after this long")
    gc_guard: bool = param(True, "", desc="keep the garbage collector out of the solve")
