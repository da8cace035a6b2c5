"""The joint map between the simplified model's joint coordinates and real joint angles.

The paper's simplified model replaces link rotation by a transversal link displacement
φ [m]; a rotational snake has joint angles q [rad]. The paper gives no mapping. NOTES.md
cites one remark (5.2 cm of amplitude ≈ 16° for 18 cm links), i.e. q ≈ φ / l. snake_mj makes
the map explicit, documented and configurable (``mujoco.joint_map``, ``joint_map_length``):

    q_i = sign · φ_i / L,    L = mujoco.joint_map_length (0 → the link length)

Angle convention: link i's absolute angle is θ_i (tail link 1 ... head link N) and joint i,
between links i and i+1, has angle q_i = θ_{i+1} - θ_i (the MuJoCo hinge of link i+1 relative
to link i, about +z). ``sign`` is fixed so that both plants agree: a positive joint offset φ_o
turns both in the same direction (counter-clockwise, θ increasing, as (7) says), see docs/mujoco_plant.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snake_mj.core.config import ConfigError, Scenario

SIGN = +1.0
"""q_i = SIGN · φ_i / L, so φ_i ≈ L (θ_{i+1} - θ_i).

Measured, not assumed (tests/test_mujoco_signs.py): on the simplified plant a constant
positive offset φ_o turns the robot counter-clockwise (θ increases, (7)); on the MuJoCo plant
positive hinge angles q_i = θ_{i+1} - θ_i bend the body to the left (counter-clockwise from
tail to head) and the gait then carries it round to the left, θ increasing. SIGN = -1 (the
literature's φ_i = θ_i - θ_{i+1}) makes the two plants turn in opposite directions, and the
paper's heading loop then diverges on MuJoCo within 2 s of the triangle scenario. The gait's
direction of travel (towards the head for λ̇ > 0) does not depend on the sign."""


@dataclass(frozen=True)
class JointMap:
    """q = sign · φ / length; φ in metres, q in radians."""

    length: float
    sign: float = SIGN

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> "JointMap":
        mj = scenario.mujoco
        if mj.joint_map != "linear":  # config validation already restricts the choices
            raise ConfigError(f"mujoco.joint_map = {mj.joint_map!r}: allowed values are 'linear'")
        length = mj.joint_map_length or scenario.robot.link_length
        return cls(length=float(length))

    def to_q(self, phi):
        """Joint angles [rad] (or rates) from simplified coordinates [m] (or m/s, m/s^2)."""
        return (self.sign / self.length) * np.asarray(phi)

    def to_phi(self, q):
        """Simplified coordinates [m] from joint angles [rad] (or their rates)."""
        return (self.length / self.sign) * np.asarray(q)
