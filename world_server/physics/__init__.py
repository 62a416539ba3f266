"""The physics of the lab: Bullet scene, the ball in air, contacts."""

# the lab's bodies in a PyBullet client
# materials and what the ball touched
from .contacts import (
    ARM_RESTITUTION,
    BALL_FRICTION,
    BALL_RESTITUTION,
    GROUND,
    GROUND_RESTITUTION,
    LINING_FRICTION,
    LINING_RESTITUTION,
    MAX_SUBSTEPS,
    MAX_TRAVEL_M,
    BallContacts,
    Contact,
)

# the ball in air: quadratic drag and RK4
from .drag import AIR_DENSITY_KG_M3, BALL_MASS_KG, DRAG_CD, acceleration, drag_k_per_m, draw_drag_k, rk4_step

# the arm as its robot controller models it
from .model_arm import ModelArm
from .scene import add_ball, add_ground, finger_joints, index_arm, link_names, load_arm

__all__ = [
    "ModelArm",
    "add_ball",
    "add_ground",
    "finger_joints",
    "index_arm",
    "link_names",
    "load_arm",
    "AIR_DENSITY_KG_M3",
    "BALL_MASS_KG",
    "DRAG_CD",
    "acceleration",
    "draw_drag_k",
    "drag_k_per_m",
    "rk4_step",
    "GROUND",
    "Contact",
    "ARM_RESTITUTION",
    "BALL_FRICTION",
    "BALL_RESTITUTION",
    "GROUND_RESTITUTION",
    "LINING_FRICTION",
    "LINING_RESTITUTION",
    "MAX_SUBSTEPS",
    "MAX_TRAVEL_M",
    "BallContacts",
]
