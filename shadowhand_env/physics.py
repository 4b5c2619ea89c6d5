"""PyBullet physics of the Shadow Hand and the block: loading, motors, stepping, state read-out.

This is the only module that talks to pybullet. It knows nothing of goals or rewards (those live in
`block_env`). Every call passes the client id, so several instances coexist in one process, each with
its own DIRECT connection. Quaternions cross the boundary here: pybullet's (x,y,z,w) in, (w,x,y,z) out.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np

from shadowhand_env import joints as J
from shadowhand_env.kinematics import MOUNT_EULER, MOUNT_POSITION
from shadowhand_env.rotations import from_euler, from_pybullet, to_pybullet
from shadowhand_env.urdf import URDF_PATH


class _QuietStdout:
    """Silence fds 1 and 2 for a moment: pybullet's C code prints a 'pybullet build time' banner (on
    import, on connect, in the renderer), which would otherwise land in every command's output."""

    def __enter__(self) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        self._saved = [os.dup(1), os.dup(2)]
        self._null = open(os.devnull, "w")  # noqa: SIM115 - closed in __exit__
        os.dup2(self._null.fileno(), 1)
        os.dup2(self._null.fileno(), 2)

    def __exit__(self, *exc) -> None:
        try:  # the banner may sit in C's stdio buffer: flush it into /dev/null before the fds return
            import ctypes

            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
        for fd, saved in zip((1, 2), self._saved, strict=True):
            os.dup2(saved, fd)
            os.close(saved)
        self._null.close()


def _import_pybullet():
    with _QuietStdout():
        import pybullet
    return pybullet


pb = _import_pybullet()


@dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings; the defaults are the tuned ones (see README, 'Physics settings')."""

    # 4 substeps of 10 ms make the 25 Hz control step. Gymnasium-Robotics uses 20 x 2 ms; with the servo
    # rate below, 10 ms substeps hold, reach and track as well and step ~2x faster than 10 x 4 ms
    # (benchmarks/physics_sweep.py); at 13 ms the servo oscillates.
    timestep: float = 0.010  # s
    substeps: int = 4
    solver_iterations: int = 15
    # PyBullet's POSITION_CONTROL gain is a per-substep error-correction fraction; stated per second so
    # that changing the substep length keeps the servo's time constant (10/s -> 0.1 at 10 ms). 10/s is
    # the MuJoCo hand's: its position actuators (kp 1, joint damping 0.1; wrist kp 5, damping 0.5) are
    # overdamped with a 0.1 s time constant. A stiffer servo (25/s) made exploration noise shake the block
    # off the fingers and tumble it, and DDPG+HER did not learn the task (benchmarks/learnability_probe.py).
    servo_rate: float = 10.0
    velocity_gain: float = 1.0
    block_half_size: float = 0.025  # m
    block_density: float = 567.0  # kg/m^3
    block_friction: float = 1.0
    hand_friction: float = 1.0
    spinning_friction: float = 0.001
    finger_contacts: bool = True  # fingertips collide with the palm and the thumb with the fingers
    floor_height: float = -0.25  # m; catches a dropped block so its state stays bounded

    @property
    def position_gain(self) -> float:
        return min(1.0, self.servo_rate * self.timestep)

    @property
    def control_dt(self) -> float:
        return self.timestep * self.substeps


PALM_SURFACE_Z = 0.0111  # m, world height of the palm's upper face at the rest wrist pose
BLOCK_REST_XY = (0.008, -0.015)  # m, where a resting block sits: clear of the thumb's base
# The goal drawn beside the palm, not inside the block (Gymnasium-Robotics shows its target the same way).
TARGET_OFFSET = (0.12, 0.0, 0.0)  # m
TARGET_RGBA = (0.25, 0.8, 0.35, 0.45)


class DisplayError(ValueError):
    """No display for PyBullet's GUI window; the message says what to use instead, in one line."""


def gui_available(environ=None) -> bool:
    """Whether a GUI window can open: on Linux pybullet's GUI needs an X display, and connecting without
    one aborts the whole process instead of raising, so the check must come first."""
    env = os.environ if environ is None else environ
    if sys.platform.startswith("linux"):
        return bool(env.get("DISPLAY"))
    return True


class HandPhysics:
    """One PyBullet world: a fixed-base Shadow Hand, palm up, and a free cube."""

    def __init__(self, config: PhysicsConfig | None = None, *, gui: bool = False, show_target: bool = False) -> None:
        """`gui` opens PyBullet's own window (render_mode "human"); `show_target` adds the goal as a
        visual-only cube (rendering only). Neither changes the dynamics: the target has no collision shape
        and no mass, so the trajectories are bit-identical with and without it (a test checks)."""
        self.config = config or PhysicsConfig()
        self.client = -1
        self.show_target = bool(show_target)
        self.target = None
        self._target_pose = None
        if gui and not gui_available():
            raise DisplayError('render_mode="human" needs a display (DISPLAY is not set); use '
                               'render_mode="rgb_array" or `sagail replay --video FILE.mp4`')  # fmt: skip
        with _QuietStdout():
            self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.client < 0:
            raise DisplayError('pybullet could not open its GUI window; use render_mode="rgb_array"')
        self.gui = bool(gui)
        self._build()

    def _build(self) -> None:
        """Create the world from scratch. Every reset does this: `restoreState` leaves PyBullet's contact
        caches from the previous episode behind, and then an episode depends on what ran before it."""
        c = self.config
        pb.resetSimulation(physicsClientId=self.client)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.client)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=c.timestep,
            numSolverIterations=c.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            physicsClientId=self.client,
        )
        mount_q = to_pybullet(from_euler(MOUNT_EULER))
        self.hand = pb.loadURDF(
            str(URDF_PATH), MOUNT_POSITION, mount_q, useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client,
        )  # fmt: skip
        n = pb.getNumJoints(self.hand, physicsClientId=self.client)
        names = [pb.getJointInfo(self.hand, j, physicsClientId=self.client)[1].decode() for j in range(n)]
        # Map by name, never by the order the parser returns.
        self.joint_ids = [names.index(name) for name in J.JOINT_NAMES]
        self.link_ids = {pb.getJointInfo(self.hand, j, physicsClientId=self.client)[12].decode(): j for j in range(n)}
        self.link_ids["forearm"] = -1
        info = [pb.getJointInfo(self.hand, j, physicsClientId=self.client) for j in self.joint_ids]
        self.max_forces = np.array([i[10] for i in info])
        for link in [-1, *range(n)]:
            pb.changeDynamics(self.hand, link, lateralFriction=c.hand_friction,
                              spinningFriction=c.spinning_friction, physicsClientId=self.client)  # fmt: skip
        # Passive joints are held by the motors alone: turn off pybullet's default velocity motors.
        pb.setJointMotorControlArray(self.hand, self.joint_ids, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * J.N_JOINTS, physicsClientId=self.client)  # fmt: skip
        if c.finger_contacts:
            self._enable_finger_contacts()
        self.block = self._make_block()
        if c.floor_height is not None:
            plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=self.client)
            self.floor = pb.createMultiBody(0, plane, basePosition=[0, 0, c.floor_height],
                                            physicsClientId=self.client)  # fmt: skip
            # The floor only catches the block: the hand never reaches it, and its ~25 links against an
            # infinite plane would be broadphase pairs every substep (trajectories are bit-identical without).
            pb.setCollisionFilterGroupMask(self.floor, -1, 2, 2, physicsClientId=self.client)
            pb.setCollisionFilterGroupMask(self.block, -1, 3, 3, physicsClientId=self.client)
        self.target = self._make_target() if self.show_target else None
        if self.target is not None and self._target_pose is not None:
            self.set_target_pose(*self._target_pose)

    # -- construction ---------------------------------------------------------------------------------
    def _make_block(self) -> int:
        c = self.config
        h = c.block_half_size
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[h, h, h], physicsClientId=self.client)
        visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[h, h, h], rgbaColor=[0.9, 0.5, 0.2, 1],
                                      physicsClientId=self.client)  # fmt: skip
        mass = c.block_density * (2 * h) ** 3
        body = pb.createMultiBody(mass, shape, visual, basePosition=[0, 0, 0.1], physicsClientId=self.client)
        pb.changeDynamics(body, -1, lateralFriction=c.block_friction, spinningFriction=c.spinning_friction,
                          rollingFriction=0.0, linearDamping=0.0, angularDamping=0.0,
                          physicsClientId=self.client)  # fmt: skip
        return body

    def _make_target(self) -> int:
        """The goal orientation as a translucent cube: a visual shape only (no collision shape, mass 0), so
        the solver never sees it; created last, so the hand's and the block's body ids do not move."""
        h = self.config.block_half_size
        visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[h, h, h], rgbaColor=list(TARGET_RGBA),
                                      physicsClientId=self.client)  # fmt: skip
        return pb.createMultiBody(0.0, -1, visual, basePosition=[0, 0, -1.0], physicsClientId=self.client)

    def set_target_pose(self, position, quat_wxyz) -> None:
        """Where the target cube is drawn (kept across resets); a no-op without `show_target`."""
        self._target_pose = (np.asarray(position, dtype=np.float64), np.asarray(quat_wxyz, dtype=np.float64))
        if self.target is not None:
            pos = (self._target_pose[0] + np.asarray(TARGET_OFFSET)).tolist()
            pb.resetBasePositionAndOrientation(self.target, pos, to_pybullet(self._target_pose[1]).tolist(),
                                               physicsClientId=self.client)  # fmt: skip

    def _enable_finger_contacts(self) -> None:
        """Self-collision is off for the hand (it costs ~2x in stepping); re-enable only the pairs that
        matter for manipulation: finger middle/distal links against the palm, thumb against fingers."""
        L = self.link_ids
        fingers = [f"{p}{s}" for p in ("ff", "mf", "rf", "lf") for s in ("middle", "distal")]
        thumb = ["thmiddle", "thdistal"]
        pairs = [(f, "palm") for f in fingers + thumb] + [(t, f) for t in thumb for f in fingers]
        for a, b in pairs:
            pb.setCollisionFilterPair(self.hand, self.hand, L[a], L[b], 1, physicsClientId=self.client)

    # -- control and stepping --------------------------------------------------------------------------
    def set_joint_positions(self, q: np.ndarray) -> None:
        for j, v in zip(self.joint_ids, q, strict=True):
            pb.resetJointState(self.hand, j, float(v), 0.0, physicsClientId=self.client)

    def command(self, joint_targets: np.ndarray) -> None:
        """Position targets for all 24 joints (followers already copying their leader)."""
        c = self.config
        pb.setJointMotorControlArray(
            self.hand, self.joint_ids, pb.POSITION_CONTROL,
            targetPositions=joint_targets.tolist(), targetVelocities=[0.0] * J.N_JOINTS,
            forces=self.max_forces.tolist(), positionGains=[c.position_gain] * J.N_JOINTS,
            velocityGains=[c.velocity_gain] * J.N_JOINTS, physicsClientId=self.client,
        )  # fmt: skip

    def step(self) -> None:
        for _ in range(self.config.substeps):
            pb.stepSimulation(physicsClientId=self.client)

    # -- block -----------------------------------------------------------------------------------------
    def set_block_pose(self, position, quat_wxyz, remove_hand_block: bool = False) -> None:
        pb.resetBasePositionAndOrientation(
            self.block, list(map(float, position)), to_pybullet(quat_wxyz).tolist(), physicsClientId=self.client
        )
        pb.resetBaseVelocity(self.block, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def hide_block(self) -> None:
        """Move the block far away (for joint-tracking checks without an object)."""
        self.set_block_pose([5.0, 5.0, -1.0], [1.0, 0, 0, 0])
        pb.changeDynamics(self.block, -1, mass=0.0, physicsClientId=self.client)

    # -- state -----------------------------------------------------------------------------------------
    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        states = pb.getJointStates(self.hand, self.joint_ids, physicsClientId=self.client)
        q = np.fromiter((s[0] for s in states), np.float64, J.N_JOINTS)
        dq = np.fromiter((s[1] for s in states), np.float64, J.N_JOINTS)
        return q, dq

    def block_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position (3), quaternion w,x,y,z (4), linear velocity (3), angular velocity (3)."""
        pos, orn = pb.getBasePositionAndOrientation(self.block, physicsClientId=self.client)
        lin, ang = pb.getBaseVelocity(self.block, physicsClientId=self.client)
        return np.array(pos), from_pybullet(np.array(orn)), np.array(lin), np.array(ang)

    def in_palm_frame(self, point) -> np.ndarray:
        """A world point in the palm link's frame (pybullet's own transform maths: this runs every step)."""
        s = pb.getLinkState(self.hand, self.link_ids["palm"], computeForwardKinematics=True,
                            physicsClientId=self.client)  # fmt: skip
        inv_pos, inv_orn = pb.invertTransform(s[4], s[5])
        return np.array(pb.multiplyTransforms(inv_pos, inv_orn, list(map(float, point)), (0, 0, 0, 1))[0])

    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        s = pb.getLinkState(self.hand, self.link_ids["palm"], computeForwardKinematics=True,
                            physicsClientId=self.client)  # fmt: skip
        return np.array(s[4]), from_pybullet(np.array(s[5]))

    def link_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World pose (position, w,x,y,z) of every hand link frame, for replay and rendering."""
        out = {}
        base = pb.getBasePositionAndOrientation(self.hand, physicsClientId=self.client)
        out["forearm"] = (np.array(base[0]), from_pybullet(np.array(base[1])))
        for name, j in self.link_ids.items():
            if j < 0:
                continue
            s = pb.getLinkState(self.hand, j, computeForwardKinematics=True, physicsClientId=self.client)
            out[name] = (np.array(s[4]), from_pybullet(np.array(s[5])))
        return out

    def set_state(self, observation: np.ndarray, joint_targets: np.ndarray | None = None) -> None:
        """Put the world in the state a 61-dim observation describes (joints, block pose and velocity):
        a planning copy mirrors the scene this way. Contact caches are not part of it."""
        o = np.asarray(observation, dtype=np.float64)
        for j, q, dq in zip(self.joint_ids, o[:24], o[24:48], strict=True):
            pb.resetJointState(self.hand, j, float(q), float(dq), physicsClientId=self.client)
        pb.resetBasePositionAndOrientation(self.block, o[54:57].tolist(), to_pybullet(o[57:61]).tolist(),
                                           physicsClientId=self.client)  # fmt: skip
        pb.resetBaseVelocity(self.block, o[48:51].tolist(), o[51:54].tolist(), physicsClientId=self.client)
        if joint_targets is not None:
            self.command(np.asarray(joint_targets, dtype=np.float64))

    def reset_world(self) -> None:
        self._build()

    def save(self) -> int:
        return pb.saveState(physicsClientId=self.client)

    def restore(self, state_id: int) -> None:
        pb.restoreState(state_id, physicsClientId=self.client)

    def remove_state(self, state_id: int) -> None:
        pb.removeState(state_id, physicsClientId=self.client)

    def render(self, width: int = 256, height: int = 256) -> np.ndarray:
        view = pb.computeViewMatrix([0.25, -0.3, 0.3], [-0.01, -0.03, 0.02], [0, 0, 1])
        proj = pb.computeProjectionMatrixFOV(45, width / height, 0.01, 2.0)
        with _QuietStdout():  # the renderer prints pybullet's banner too
            _, _, rgba, _, _ = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                                 physicsClientId=self.client)  # fmt: skip
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()

    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                pb.disconnect(physicsClientId=self.client)
            except pb.error:
                pass
            self.client = -1
