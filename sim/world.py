"""Things in the world besides the vehicle: graspable objects (planes and contact: sim/contact)."""

from __future__ import annotations

import math

from sim.profile import GraspObject

Vec3 = tuple[float, float, float]


class Grasp:
    """One object: it rests where it is until a closing gripper takes it within reach, then
    rides at the tool tip (its mass on the arm's tip) until the gripper opens."""

    def __init__(self, spec: GraspObject):
        self.spec = spec
        self.p_w: Vec3 = spec.p_w
        self.held = False
        self.grasped_at_s: float | None = None
        self.released_at_s: float | None = None

    def update(self, t_s: float, tip_w: Vec3, gripper_closed: bool, arm) -> None:
        if self.held:
            self.p_w = tip_w
            if not gripper_closed:
                self.held = False
                self.released_at_s = t_s
                arm.release_payload()
        elif gripper_closed and math.dist(tip_w, self.p_w) <= self.spec.grasp_radius_m:
            self.held = True
            self.grasped_at_s = t_s
            arm.attach_payload(self.spec.mass_kg)
