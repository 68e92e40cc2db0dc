r"""Import a robot model file (URDF or MJCF) as [`RobotParams`][twip.params.RobotParams].

[`import_robot`][twip.robot_import.import_robot] reads the file with MuJoCo's own
compiler (``mujoco.MjSpec``; a URDF is read with ``fusestatic="false"`` so that its base
link survives), finds or is told the two wheel joints and the body, locks every other
joint at a posture (default: the model's zero posture, ``qpos0``) and derives every
field of ``RobotParams`` from the compiled model. Each value comes with the place it was
read from (`ImportedRobot.sources`); whatever cannot be derived raises
[`RobotImportError`][twip.exceptions.RobotImportError] naming the missing element and
the option that supplies it.

The import is a chain of named steps, one module each: `loading` (read the file and
check its values before MuJoCo compiles it), `prepare` (find the wheels and the body,
lock every other joint at the posture, strip the model), `axle` (measure the wheel
hinges' skew; align them within 2° / 5 mm, refuse beyond), `geometry` (mass properties,
wheel radius and contact patches), `derive` (the body, the wheels, the surface and the
limits, then [`RobotParams`][twip.params.RobotParams]) and `conventions` (what the
import gives: [`RobotConventions`][twip.robot_import.RobotConventions] and
[`ImportedRobot`][twip.robot_import.ImportedRobot]).

Frames (all derived from the model at the locked posture):

* the **axle** runs through the two wheel centres (each wheel's CoM projected on its
  hinge axis, after the alignment); its direction $a$ points from the right wheel
  to the left one. ``wheel_distance`` is the **contact track**: the distance along the
  axle between the middles of the two wheels' contact patches (their collision
  geometry's outermost points); the distance between the wheel CoMs is reported beside
  it (`ImportedRobot.wheel_centre_distance`). The right wheel is the one on the body
  frame's −y side (x forward, y left, z up, as ROS REP 103 and twip);
* the **upright body frame** $(f, a, u)$: $u$ is the body frame's z axis
  made normal to the axle, $f = a \times u$ points forward;
* the **CoM-line frame** is the upright body frame turned about the axle by the CoM
  pitch offset $\delta = \operatorname{atan2}(c\cdot f, c\cdot u)$, where
  $c$ is the axle-to-CoM vector of the body (every body but the wheels'
  subtrees, locked joints included); its z axis points from the axle to the CoM, and
  twip's pitch φ is the lean of that axis. $L = |c_\perp|$.

The body inertia is the MuJoCo composite inertia of the body's bodies about their
common CoM, expressed in the CoM-line frame; its diagonal becomes
``body_inertia_xx/yy/zz`` and the products of inertia that ``RobotParams`` cannot hold
are reported in `ImportedRobot.dropped` with their size.

Nothing is invented: a rolling resistance is imported only from the file (MuJoCo's
rolling friction of condim-6 wheel contacts), else it is 0.
"""

from twip.robot_import.axle import (
    AXLE_ANGLE_TOLERANCE,
    AXLE_OFFSET_TOLERANCE,
    align_axle,
    measure_axle,
)
from twip.robot_import.conventions import (
    CONTACT_MODES,
    CONVENTIONS_TABLE,
    AxleAlignment,
    ImportedRobot,
    RobotConventions,
    check_output_path,
    read_conventions,
    suggested_sampling_period,
)
from twip.robot_import.derive import SYMMETRY_TOLERANCE, import_robot
from twip.robot_import.geometry import AXIS_TOLERANCE, WheelContact, wheel_contact
from twip.robot_import.loading import load_spec
from twip.robot_import.prepare import PreparedRobot, prepare_robot

__all__ = [
    "AXIS_TOLERANCE",
    "AXLE_ANGLE_TOLERANCE",
    "AXLE_OFFSET_TOLERANCE",
    "CONTACT_MODES",
    "CONVENTIONS_TABLE",
    "SYMMETRY_TOLERANCE",
    "AxleAlignment",
    "ImportedRobot",
    "PreparedRobot",
    "RobotConventions",
    "WheelContact",
    "align_axle",
    "check_output_path",
    "import_robot",
    "load_spec",
    "measure_axle",
    "prepare_robot",
    "read_conventions",
    "suggested_sampling_period",
    "wheel_contact",
]
