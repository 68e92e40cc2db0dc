r"""The robot as a PyBullet multibody: `build_robot` and its physics settings.

Built from [`RobotParams`][twip.params.RobotParams] in the same conventions as the MuJoCo
model (`twip.plants.mujoco.model`):

* **Body**: the multibody's base, whose link frame is the axle midpoint (x forward,
  y left along the axle, z along the body's long axis), mass $m_b$ at
  $(0, 0, L)$ with principal inertia $(I_{xx}, I_{yy}, I_{zz})$; a box
  collides with the floor once the robot falls.
* **Wheels**: two links on revolute joints about the body's y axis at
  $y = \mp W/2$ (right, left; PyBullet's link indices `WHEEL_LINKS`), mass
  $m_w$, inertia $I_{wd}$ about a diameter and $I_w$ about the axle
  (set with ``changeDynamics``; PyBullet would otherwise derive them from the shape).
  Each wheel touches the floor through a sphere of radius R, a single contact point
  straight below the wheel centre, as the MuJoCo plant's (no torsional drag when the
  robot turns on the spot).
* **Motors**: torque control. PyBullet's default velocity motors are disabled (force
  0); the plant applies $-\tau_j - b(\dot\theta_j - \dot\phi)$ on the joint (the
  joint's positive torque acts on the wheel, the paper's $\tau_j$ on the body).
* **Contact**: Bullet's rigid contact with Coulomb friction $\mu_s$ (the floor's
  friction is 1 and Bullet multiplies the two), no rolling or spinning friction, no
  restitution; the floor is Bullet's plane z = 0. An incline tilts gravity,
  $g(-\sin\alpha, 0, -\cos\alpha)$, over the flat floor (the MuJoCo plant's
  ``slope="gravity"``), so the world frame is the floor's frame.
* **Damping**: Bullet's default linear and angular damping (0.04) are set to zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pybullet

from twip.params import RobotParams

#: PyBullet link indices of the wheels ``[right, left]`` (the base, the body, is −1).
WHEEL_LINKS: tuple[int, int] = (0, 1)
#: Index PyBullet gives the base link.
BASE_LINK: int = -1
#: Default integration timestep in [s]: Bullet's integrator is first order, and the pitch
#: differs from the built-in plant's by ~1.3e-4 rad over a 2 s release at 0.5 ms (twice
#: that at 1 ms).
DEFAULT_TIMESTEP: float = 0.0005
#: Default iterations of Bullet's constraint solver per timestep.
DEFAULT_SOLVER_ITERATIONS: int = 100


@dataclass(frozen=True)
class RobotHandles:
    """PyBullet ids of one simulated robot.

    Attributes:
        client: The physics client (a DIRECT connection of its own).
        robot: The robot's multibody id.
        floor: The floor's multibody id.
    """

    client: int
    robot: int
    floor: int


def build_robot(params: RobotParams, *, timestep: float = DEFAULT_TIMESTEP,
                solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
                incline: float = 0.0) -> RobotHandles:
    """Connect a new DIRECT PyBullet client and build the robot on its floor in it.

    Args:
        params: Robot parameters.
        timestep: Integration timestep in [s].
        solver_iterations: Iterations of Bullet's constraint solver per timestep.
        incline: Slope of the floor in [rad], rising along +x (tilts gravity).

    Returns:
        The client's, the robot's and the floor's ids; the caller disconnects the client.
    """
    p = params
    client = pybullet.connect(pybullet.DIRECT)
    kw = {"physicsClientId": client}
    # gravity in the floor's frame (the MuJoCo plant's slope="gravity")
    pybullet.setGravity(-p.gravity * math.sin(incline), 0.0, -p.gravity * math.cos(incline), **kw)
    pybullet.setPhysicsEngineParameter(fixedTimeStep=timestep, numSubSteps=0,
                                       numSolverIterations=solver_iterations,
                                       deterministicOverlappingPairs=1,
                                       # no early exit: it leaves the two wheels' impulses
                                       # unequal (a yaw from equal torques)
                                       solverResidualThreshold=0.0, **kw)
    floor_shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, **kw)
    floor = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=floor_shape, **kw)
    R, W, L = p.wheel_radius, p.wheel_distance, p.axle_to_com
    body_half = (0.07, max(0.5 * W - R - 0.01, 0.02), L)
    box = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(body_half),
                                        collisionFramePosition=[0.0, 0.0, L], **kw)
    sphere = pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=R, **kw)
    identity = [0.0, 0.0, 0.0, 1.0]
    robot = pybullet.createMultiBody(
        baseMass=p.body_mass, baseCollisionShapeIndex=box, basePosition=[0.0, 0.0, R],
        baseInertialFramePosition=[0.0, 0.0, L], baseInertialFrameOrientation=identity,
        linkMasses=[p.wheel_mass, p.wheel_mass], linkCollisionShapeIndices=[sphere, sphere],
        linkVisualShapeIndices=[-1, -1],
        linkPositions=[[0.0, -0.5 * W, 0.0], [0.0, 0.5 * W, 0.0]],
        linkOrientations=[identity, identity],
        linkInertialFramePositions=[[0.0, 0.0, 0.0]] * 2,
        linkInertialFrameOrientations=[identity, identity],
        linkParentIndices=[0, 0], linkJointTypes=[pybullet.JOINT_REVOLUTE] * 2,
        linkJointAxis=[[0.0, 1.0, 0.0]] * 2, **kw)
    pybullet.changeDynamics(floor, BASE_LINK, lateralFriction=1.0, rollingFriction=0.0,
                            spinningFriction=0.0, restitution=0.0, **kw)
    pybullet.changeDynamics(
        robot, BASE_LINK, localInertiaDiagonal=[p.body_inertia_xx, p.body_inertia_yy,
                                                p.body_inertia_zz],
        linearDamping=0.0, angularDamping=0.0, lateralFriction=p.friction_coefficient,
        restitution=0.0, **kw)
    wheel_inertia = [p.wheel_diametral_inertia, p.wheel_inertia, p.wheel_diametral_inertia]
    for link in WHEEL_LINKS:
        pybullet.changeDynamics(
            robot, link, localInertiaDiagonal=wheel_inertia, lateralFriction=p.friction_coefficient,
            rollingFriction=0.0, spinningFriction=0.0, restitution=0.0, jointDamping=0.0,
            linearDamping=0.0, angularDamping=0.0, **kw)
    # disable the default velocity motors: the joints are torque controlled
    pybullet.setJointMotorControlArray(robot, list(WHEEL_LINKS), pybullet.VELOCITY_CONTROL,
                                       forces=[0.0, 0.0], **kw)
    return RobotHandles(client=client, robot=robot, floor=floor)
