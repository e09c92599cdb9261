"""The MuJoCo environment classes of the study: thin subclasses of gymnasium's v5 envs.

Why subclasses and not new envs: the v5 classes already define the dynamics step, reset
noise, termination and rendering that the paper's domains share. Each class here changes
only what its domain changes (the model file, the observation size, or one reward term), so
steps/s stay those of the stock env and a reader sees the whole difference at a glance.

Targets (learners never read their rewards; evaluation does):
- `ReacherNJointsEnv`: Reacher-v5 on an n-joint arm; observation in Reacher-v5's layout.
- `HalfCheetah3LegsEnv`, `Walker2dHeadEnv`: the stock classes on the edited models.
- `HalfCheetahStandEnv`: the stock cheetah rewarded for standing up (see its docstring).

Sources (the paper's source MDPs, with a reward the decoder can be scored on):
- `ReacherNJointsEnv(n_joints=2, xml_file="reacher.xml")`: stock Reacher-v5 with
  the kinematics fix described in that class.
- `HalfCheetahObsRewardEnv`, `Walker2dObsRewardEnv`: stock HalfCheetah-v5 / Walker2d-v5
  (same model, dynamics, observation, termination) except that the forward reward is the x
  velocity *in the next observation* (qvel[0]; Walker2d clips it to +-10 like its
  observation) instead of the x displacement over the env step divided by dt. The
  displacement needs the x position, which the observation excludes, and over the 5 (4)
  physics substeps it differs from the final velocity by 0.2 (0.1) on average. With this
  change the source reward is an exact function of (state, action, next state), which the
  preference loss and the MPC need. DESIGN.md §2 records the authors' source reward as
  "forward velocity - 0.1 |a|^2" too.
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv
from gymnasium.spaces import Box

from cdpc.envs import morphology

WALKER_VELOCITY_CLIP = 10.0  # Walker2d-v5 clips qvel to +-10 in its observation


def reacher_obs_dim(n_joints: int) -> int:
    """cos and sin of each joint, target x y, joint velocities, fingertip - target x y."""
    return 3 * n_joints + 4


class ReacherNJointsEnv(ReacherEnv):
    """Reacher-v5 with an n-joint arm (`morphology.reacher_xml`), same reward and reset.

    Observation, in Reacher-v5's layout: cos(q_1..n), sin(q_1..n), target x y,
    dq_1..n, (fingertip - target) x y; 3n + 4 numbers. Action: n torques in [-1, 1].

    One fix to Reacher-v5: body positions are recomputed (mj_kinematics) after the physics
    step. Reacher integrates with RK4, after which MuJoCo's body positions are those of the
    last Runge-Kutta stage, not of the final state; stock v5 reads them for fingertip -
    target and for the reward, which then lag the joint angles by up to 0.02 m. With the
    fix the observation and the reward are functions of the state after the step, so a
    state can be set from an observation and stepped exactly (cdpc.envs.simulate).
    """

    def __init__(self, n_joints: int = 3, xml_file: str | None = None, **kwargs):
        super().__init__(xml_file=xml_file or morphology.reacher_xml(n_joints), **kwargs)
        utils.EzPickle.__init__(self, n_joints, xml_file, **kwargs)
        if self.model.nu != n_joints or self.model.nq != n_joints + 2:
            raise ValueError(f"{self.fullpath} is not a {n_joints}-joint reacher")
        self.n_joints = n_joints
        self.observation_space = Box(
            low=-np.inf, high=np.inf, shape=(reacher_obs_dim(n_joints),), dtype=np.float64
        )
        # Live views into mjData: cheaper than looking the bodies up by name every step.
        self._fingertip = self.data.body("fingertip")
        self._target = self.data.body("target")

    def _step_mujoco_simulation(self, ctrl, n_frames):
        super()._step_mujoco_simulation(ctrl, n_frames)
        mujoco.mj_kinematics(self.model, self.data)

    def get_body_com(self, body_name):
        if body_name == "fingertip":
            return self._fingertip.xpos
        if body_name == "target":
            return self._target.xpos
        return super().get_body_com(body_name)

    def _get_obs(self):
        n = self.n_joints
        qpos, qvel = self.data.qpos, self.data.qvel
        return np.concatenate(
            [
                np.cos(qpos[:n]),
                np.sin(qpos[:n]),
                qpos[n:],
                qvel[:n],
                (self._fingertip.xpos - self._target.xpos)[:2],
            ]
        )


class HalfCheetah3LegsEnv(HalfCheetahEnv):
    """HalfCheetah-v5 on `morphology.halfcheetah_3legs_xml()`: observation 23, action 9."""

    def __init__(self, xml_file: str | None = None, **kwargs):
        super().__init__(xml_file=xml_file or morphology.halfcheetah_3legs_xml(), **kwargs)
        utils.EzPickle.__init__(self, xml_file, **kwargs)


class Walker2dHeadEnv(Walker2dEnv):
    """Walker2d-v5 on `morphology.walker_head_xml()`: observation 19, action 7."""

    def __init__(self, xml_file: str | None = None, **kwargs):
        super().__init__(xml_file=xml_file or morphology.walker_head_xml(), **kwargs)
        utils.EzPickle.__init__(self, xml_file, **kwargs)


class HalfCheetahStandEnv(HalfCheetahEnv):
    """The stock HalfCheetah robot rewarded for standing up (the paper's cross-task target).

    reward = height_weight * z_torso + upright_weight * |sin(pitch)| - ctrl_cost_weight * |a|^2

    z_torso = 0.7 + rootz is the height of the torso's centre in metres (0.7 in the stock
    initial pose, higher when the cheetah rears up); pitch = rooty, so |sin(pitch)| is 0 with the torso
    level and 1 with it vertical (its long axis points up). Both read the state after the
    step. No termination, 1000 steps, as HalfCheetah-v5.
    """

    def __init__(
        self,
        height_weight: float = 1.0,
        upright_weight: float = 1.0,
        ctrl_cost_weight: float = 0.1,
        **kwargs,
    ):
        super().__init__(ctrl_cost_weight=ctrl_cost_weight, **kwargs)
        utils.EzPickle.__init__(self, height_weight, upright_weight, ctrl_cost_weight, **kwargs)
        self._height_weight = height_weight
        self._upright_weight = upright_weight
        self._rest_height = float(self.model.body("torso").pos[2])

    def _get_rew(self, x_velocity: float, action):
        height = self._height_weight * (self._rest_height + self.data.qpos[1])
        upright = self._upright_weight * abs(np.sin(self.data.qpos[2]))
        ctrl_cost = self.control_cost(action)
        reward = height + upright - ctrl_cost
        return reward, {"reward_height": height, "reward_upright": upright, "reward_ctrl": -ctrl_cost}


class HalfCheetahObsRewardEnv(HalfCheetahEnv):
    """HalfCheetah-v5 whose forward reward is qvel[0] after the step (obs[8]); see module doc."""

    def _get_rew(self, x_velocity: float, action):
        return super()._get_rew(self.data.qvel[0], action)


class Walker2dObsRewardEnv(Walker2dEnv):
    """Walker2d-v5 whose forward reward is clip(qvel[0], +-10) after the step (obs[8])."""

    def _get_rew(self, x_velocity: float, action):
        velocity = np.clip(self.data.qvel[0], -WALKER_VELOCITY_CLIP, WALKER_VELOCITY_CLIP)
        return super()._get_rew(velocity, action)
