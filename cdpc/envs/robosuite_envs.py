"""robosuite tasks as gymnasium environments with flat observation vectors.

Why a thin env of our own instead of robosuite's `GymWrapper`:
- GymWrapper reports the horizon as `terminated`; a time limit is a truncation, and treating
  it as termination biases every value target computed from these trajectories.
- The source rewards must be recomputable from the observation alone (the preference loss
  and the MPC score *decoded* states with them). robosuite's shaped rewards use a few
  quantities its observation lacks (grasp and contact flags, the nut's handle site, the
  height of the nut that single-object mode parks off the table). We append those
  "reward-state" entries to the observation, computed from the simulator after each step,
  exactly as robosuite's `reward()` sees them.
- Seeding: robosuite draws object placements and joint noise from numpy's *global* random
  state, so `reset(seed=...)` seeds that global state from the env's own generator right
  before every robosuite reset. Same seed -> same observation sequence. It also draws the
  objects' sizes (Lift's cube) from that state once, when it builds the model: the env builds
  it under a fixed global seed (`MODEL_SEED`) and then gives the caller's state back, so every
  env of a task has the same objects, whatever ran before it in the process.

The observation is, in this order: the task's object keys, the reward-state keys, the robot's
proprioceptive keys (the same entries robosuite puts in `object-state` and
`robot0_proprio-state`). `TASKS` and `proprio_keys` list them statically, so `obs_layout`
gives dimensions and reward indices without building (or importing) robosuite; the env
checks the live observation against those tables when it is built.

robosuite is imported lazily: importing this module is cheap.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import weakref
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np

# ---------------------------------------------------------------------------------------
# Static description of every task and robot we use.
# ---------------------------------------------------------------------------------------

#: Proprioceptive keys robosuite 1.5.1 emits for one arm, in its order, with sizes that
#: depend on the robot's gripper (Panda: 2-finger PandaGripper; IIWA: Robotiq140, 6 joints).
_ARM_PROPRIO_KEYS = (
    ("robot0_joint_pos", 7),
    ("robot0_joint_pos_cos", 7),
    ("robot0_joint_pos_sin", 7),
    ("robot0_joint_vel", 7),
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),
    ("robot0_eef_quat_site", 4),
)
_GRIPPER_DOF = {"Panda": 2, "IIWA": 6}
ROBOTS = tuple(_GRIPPER_DOF)


def proprio_keys(robot: str) -> tuple[tuple[str, int], ...]:
    if robot not in _GRIPPER_DOF:
        raise KeyError(f"unknown robot {robot!r}; known robots: {', '.join(ROBOTS)}")
    g = _GRIPPER_DOF[robot]
    return _ARM_PROPRIO_KEYS + (("robot0_gripper_qpos", g), ("robot0_gripper_qvel", g))


@dataclass(frozen=True)
class TaskSpec:
    """One robosuite task: its env name, make() arguments and observation pieces.

    object_keys: robosuite's object observables (robot-independent for one arm).
    reward_state: (name, size, fn) with fn(raw_env) -> array, the quantities the shaped
      reward needs that robosuite does not observe (see the module docstring).
    """

    robosuite_name: str
    object_keys: tuple[tuple[str, int], ...]
    reward_state: tuple[tuple[str, int, Callable[[Any], np.ndarray]], ...] = ()


def _grasp_flag(object_attr: str) -> Callable[[Any], np.ndarray]:
    """1.0 when robosuite's `_check_grasp` (both finger pads touch the object) holds."""

    def flag(env) -> np.ndarray:
        return np.array([float(env._check_grasp(gripper=env.robots[0].gripper, object_geoms=getattr(env, object_attr)))])

    return flag


def _cube_a_touches_cube_b(env) -> np.ndarray:
    return np.array([float(env.check_contact(env.cubeA, env.cubeB))])


def _grasp_any_nut(env) -> np.ndarray:
    geoms = [g for nut in env.nuts for g in nut.contact_geoms]
    return np.array([float(env._check_grasp(gripper=env.robots[0].gripper, object_geoms=geoms))])


def _round_nut_handle_pos(env) -> np.ndarray:
    return np.array(env.sim.data.get_site_xpos(env.nuts[env.nut_id].important_sites["handle"]))


def _parked_nut_height(env) -> np.ndarray:
    """Height of the square nut robosuite parks at (10, 10, 10) in single-object mode.

    It free-falls to the floor during the first ~50 steps; while it is above the lift target
    it sets robosuite's lifting term (a min over all unplaced nuts), so the reward needs it.
    """
    (parked,) = [n for i, n in enumerate(env.nuts) if i != env.nut_id]
    return np.array([env.sim.data.body_xpos[env.obj_body_id[parked.name]][2]])


TASKS: dict[str, TaskSpec] = {
    "Lift": TaskSpec(
        "Lift",
        (("cube_pos", 3), ("cube_quat", 4), ("gripper_to_cube_pos", 3)),
        (("grasp_cube", 1, _grasp_flag("cube")),),
    ),
    "Door": TaskSpec(
        "Door",
        (
            ("door_pos", 3),
            ("handle_pos", 3),
            ("hinge_qpos", 1),
            ("door_to_eef_pos", 3),
            ("handle_to_eef_pos", 3),
            ("handle_qpos", 1),
        ),
    ),
    "NutAssemblyRound": TaskSpec(
        "NutAssemblyRound",
        (
            ("RoundNut_to_robot0_eef_pos", 3),
            ("RoundNut_to_robot0_eef_quat", 4),
            ("RoundNut_pos", 3),
            ("RoundNut_quat", 4),
        ),
        (
            ("grasp_nut", 1, _grasp_any_nut),
            ("round_nut_handle_pos", 3, _round_nut_handle_pos),
            ("parked_nut_height", 1, _parked_nut_height),
        ),
    ),
    "Stack": TaskSpec(
        "Stack",
        (
            ("cubeA_pos", 3),
            ("cubeA_quat", 4),
            ("cubeB_pos", 3),
            ("cubeB_quat", 4),
            ("cubeA_to_cubeB", 3),
            ("gripper_to_cubeA", 3),
            ("gripper_to_cubeB", 3),
        ),
        (("grasp_cubeA", 1, _grasp_flag("cubeA")), ("cubeA_touching_cubeB", 1, _cube_a_touches_cube_b)),
    ),
    # The single-object PickPlace variant with a can (robomimic's "Can" task).
    "PickPlaceCan": TaskSpec(
        "PickPlaceCan",
        (("Can_to_robot0_eef_pos", 3), ("Can_to_robot0_eef_quat", 4), ("Can_pos", 3), ("Can_quat", 4)),
    ),
}

CONTROLLERS = ("OSC_POSE", "JOINT_VELOCITY")
DEFAULT_HORIZON = 500
DEFAULT_CONTROL_FREQ = 20


def obs_layout(task: str, robot: str) -> dict[str, slice]:
    """Observation key -> slice of the flat vector, in order (object, reward-state, proprio)."""
    spec = task_spec(task)
    pieces = list(spec.object_keys) + [(n, s) for n, s, _ in spec.reward_state] + list(proprio_keys(robot))
    layout, start = {}, 0
    for key, size in pieces:
        layout[key] = slice(start, start + size)
        start += size
    return layout


def obs_dim(task: str, robot: str) -> int:
    return max(s.stop for s in obs_layout(task, robot).values())


def act_dim(task: str, robot: str, controller: str = "OSC_POSE") -> int:
    """Arm command (6 for OSC_POSE, 7 joint velocities) + 1 gripper command."""
    task_spec(task)  # validate the names
    proprio_keys(robot)
    _check_controller(controller)
    return (6 if controller == "OSC_POSE" else 7) + 1


def task_spec(task: str) -> TaskSpec:
    if task not in TASKS:
        raise KeyError(f"unknown robosuite task {task!r}; known tasks: {', '.join(TASKS)}")
    return TASKS[task]


def _check_controller(controller: str) -> None:
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")


# ---------------------------------------------------------------------------------------
# Building the raw robosuite env.
# ---------------------------------------------------------------------------------------


class _BelowError(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def import_robosuite():
    """Import robosuite with its import-time warnings (macros, robosuite_models, mink) muted.

    robosuite logs to the "robosuite_logs" logger and resets its level on import, so a
    filter (which survives that) is attached first. Errors still come through.
    """
    logging.getLogger("robosuite_logs").addFilter(_BelowError())
    import robosuite

    return robosuite


def controller_config(controller: str = "OSC_POSE") -> dict:
    """A robosuite 1.5 composite controller config: one arm part ("right") plus the gripper.

    Built from robosuite's default part config so only the arm we have is configured
    (the stock BASIC composite also lists torso/head/legs, which single arms lack).
    """
    _check_controller(controller)
    import_robosuite()
    from robosuite.controllers import load_part_controller_config

    arm = load_part_controller_config(default_controller=controller)
    arm["gripper"] = {"type": "GRIP"}
    return {"type": "BASIC", "body_parts": {"right": arm}}


MODEL_SEED = 0  # numpy's global seed while robosuite builds a task's model


@contextlib.contextmanager
def numpy_global_seed(seed: int):
    """Run the block on numpy's global stream seeded with `seed`; the caller's state comes back after."""
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


def make_raw_env(
    task: str,
    robot: str,
    controller: str = "OSC_POSE",
    horizon: int = DEFAULT_HORIZON,
    control_freq: int = DEFAULT_CONTROL_FREQ,
    **robosuite_kwargs,
):
    """The stock robosuite env our gym env wraps (also the benchmark's baseline).

    Shaped rewards, no cameras, `hard_reset=False` (a hard reset rebuilds the model, ~1 s,
    and does not change the episode given the seed).
    """
    spec = task_spec(task)
    proprio_keys(robot)  # validate the robot before the slow build
    suite = import_robosuite()
    kwargs = dict(
        robots=robot,
        controller_configs=controller_config(controller),
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        use_object_obs=True,
        reward_shaping=True,
        hard_reset=False,
        horizon=horizon,
        control_freq=control_freq,
    )
    kwargs.update(robosuite_kwargs)
    return suite.make(spec.robosuite_name, **kwargs)


# ---------------------------------------------------------------------------------------
# The gymnasium env.
# ---------------------------------------------------------------------------------------


def _close_renderer(renderer_ref) -> None:
    renderer = renderer_ref()
    if renderer is not None:
        renderer.close()


class RobosuiteEnv(gym.Env):
    """A robosuite task as a gymnasium env with a flat float64 observation.

    terminated is always False (these tasks have no terminal states); truncated is True at
    the horizon. info carries robosuite's info plus "success" (robosuite's `_check_success`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_CONTROL_FREQ}

    def __init__(
        self,
        task: str,
        robot: str,
        controller: str = "OSC_POSE",
        horizon: int = DEFAULT_HORIZON,
        render_mode: str | None = None,
        camera: str = "agentview",
        render_size: tuple[int, int] = (256, 256),
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not (isinstance(horizon, int) and horizon > 0):
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        self.task, self.robot, self.controller, self.horizon = task, robot, controller, horizon
        self.task_spec = task_spec(task)
        self.layout = obs_layout(task, robot)
        with numpy_global_seed(MODEL_SEED):  # the objects' sizes: the same in every env and process
            self.raw = make_raw_env(task, robot, controller, horizon)
            first = self.raw.reset()
        self.render_mode, self.camera, self.render_size = render_mode, camera, render_size
        self._renderer = None

        low, high = self.raw.action_spec
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        d = obs_dim(task, robot)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float64)
        self._check_layout(first)

    def _check_layout(self, obs_dict: dict) -> None:
        """Fail loudly if robosuite's observation no longer matches `TASKS` / `proprio_keys`."""
        for key, size in list(self.task_spec.object_keys) + list(proprio_keys(self.robot)):
            got = np.size(obs_dict[key]) if key in obs_dict else None
            if got != size:
                raise RuntimeError(
                    f"robosuite {self.task}/{self.robot}: observation {key!r} has size {got}, expected {size}; "
                    "update TASKS/proprio_keys in cdpc/envs/robosuite_envs.py"
                )

    def _flatten(self, obs_dict: dict) -> np.ndarray:
        parts = [np.asarray(obs_dict[k], dtype=np.float64).ravel() for k, _ in self.task_spec.object_keys]
        parts += [fn(self.raw) for _, _, fn in self.task_spec.reward_state]
        parts += [np.asarray(obs_dict[k], dtype=np.float64).ravel() for k, _ in proprio_keys(self.robot)]
        return np.concatenate(parts)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # robosuite samples from numpy's global generator; drive it from ours.
        np.random.seed(int(self.np_random.integers(2**32 - 1)))
        obs = self._flatten(self.raw.reset())
        return obs, {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        obs_dict, reward, done, info = self.raw.step(action)
        info = dict(info)
        info["success"] = bool(self.raw._check_success())
        return self._flatten(obs_dict), float(reward), False, bool(done), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            import mujoco

            height, width = self.render_size
            self._renderer = mujoco.Renderer(self.raw.sim.model._model, height=height, width=width)
            # Free the GL context at interpreter exit even if close() is never called: left to
            # garbage collection it is freed after mujoco has torn EGL down, which prints
            # errors. Registered now, after mujoco's own exit hook, so it runs before it.
            atexit.register(_close_renderer, weakref.ref(self._renderer))
        self._renderer.update_scene(self.raw.sim.data._data, camera=self.camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "raw", None) is not None:
            self.raw.close()
            self.raw = None
