"""Source rewards of the robosuite pairs as batched torch functions of observations.

Each reproduces robosuite 1.5.1's shaped `reward()` (reward_shaping=True, reward_scale=1.0)
of a Panda task from the flat observation of `cdpc.envs.robosuite_envs.RobosuiteEnv`.
robosuite computes the reward of a step from the state *after* it, so every function here
reads `next_states`; `states` and `actions` are accepted for the common signature
`reward(states, actions, next_states)` and ignored.

Contact-based terms (grasping, cube-on-cube) come from the 0/1 "reward-state" entries the env
appends to its observation; a decoded (continuous) value is clamped to [0, 1] and used as a
weight, so it is exact on real observations and differentiable in the decoded flag. The
success / lifted tests are hard thresholds as in robosuite: no gradient flows through them,
only through the distance terms.

Task constants (table heights, peg position) are robosuite's fixed model values; a test
checks them against the built envs.
"""

from __future__ import annotations

import math

import torch

from cdpc.envs.robosuite_envs import obs_layout

# robosuite model constants (world frame, metres).
LIFT_TABLE_Z = 0.8  # Lift: table_offset z
STACK_TABLE_Z = 0.8  # Stack: table_offset z
DOOR_OPEN_HINGE = 0.3  # Door: success when the hinge angle exceeds this (rad)
NUT_TABLE_OFFSET_Z = 0.82  # NutAssembly: table_offset z (on-peg height test)
NUT_TABLE_BODY_Z = 0.795  # NutAssembly: z of the table body (lift target = this + 0.2)
NUT_ROUND_PEG_XY = (0.23, -0.1)  # NutAssembly: peg2, the round nut's peg


def _reader(task: str, robot: str = "Panda"):
    layout = obs_layout(task, robot)
    dim = max(s.stop for s in layout.values())

    def read(obs: torch.Tensor, key: str) -> torch.Tensor:
        if obs.shape[-1] != dim:
            raise ValueError(f"{task}/{robot} observations must have last dimension {dim}, got shape {tuple(obs.shape)}")
        return obs[..., layout[key]]

    return read


_lift = _reader("Lift")
_door = _reader("Door")
_nut = _reader("NutAssemblyRound")
_stack = _reader("Stack")


def _reach(distance: torch.Tensor, scale: float = 10.0) -> torch.Tensor:
    return 1.0 - torch.tanh(scale * distance)


def _flag(x: torch.Tensor) -> torch.Tensor:
    return x.squeeze(-1).clamp(0.0, 1.0)


def lift_reward_of_obs(obs: torch.Tensor) -> torch.Tensor:
    """Lift: 1 if cube z > table + 0.04, else (reach + 0.25 * grasp) / 2.25."""
    cube, eef = _lift(obs, "cube_pos"), _lift(obs, "robot0_eef_pos")
    shaped = (_reach(torch.linalg.vector_norm(cube - eef, dim=-1)) + 0.25 * _flag(_lift(obs, "grasp_cube"))) / 2.25
    lifted = cube[..., 2] > LIFT_TABLE_Z + 0.04
    return torch.where(lifted, torch.ones_like(shaped), shaped)


def door_reward_of_obs(obs: torch.Tensor) -> torch.Tensor:
    """Door (latched): 1 if hinge > 0.3 rad, else 0.25 reach + clip(0.25 |handle| / (pi/2), 0.25)."""
    handle, eef = _door(obs, "handle_pos"), _door(obs, "robot0_eef_pos")
    reach = 0.25 * _reach(torch.linalg.vector_norm(handle - eef, dim=-1))
    turn = (0.25 * torch.abs(_door(obs, "handle_qpos").squeeze(-1) / (0.5 * math.pi))).clamp(-0.25, 0.25)
    shaped = reach + turn
    opened = _door(obs, "hinge_qpos").squeeze(-1) > DOOR_OPEN_HINGE
    return torch.where(opened, torch.ones_like(shaped), shaped)


def nut_assembly_round_reward_of_obs(obs: torch.Tensor) -> torch.Tensor:
    """NutAssemblyRound: 1 when the round nut sits on its peg, else the max of four stages.

    Stages (robosuite's staged_rewards): reach 0.1 (1 - tanh(10 d_handle)); grasp 0.35 g;
    lift g (0.35 + 0.15 (1 - tanh(15 dz))), dz = max(0, table_body_z + 0.2 - z) minimised over
    both nuts (the parked square nut counts while it falls, as in robosuite);
    hover lift + 0.2 (1 - tanh(10 d_xy(nut, peg))). The parked nut's reach and hover terms
    are exactly 0 in float64 (it is ~14 m away) and are left out.
    """
    nut, eef = _nut(obs, "RoundNut_pos"), _nut(obs, "robot0_eef_pos")
    handle = _nut(obs, "round_nut_handle_pos")
    grasp = _flag(_nut(obs, "grasp_nut"))
    peg_xy = nut.new_tensor(NUT_ROUND_PEG_XY)

    z_target = NUT_TABLE_BODY_Z + 0.2
    dz_round = (z_target - nut[..., 2]).clamp(min=0.0)
    dz_parked = (z_target - _nut(obs, "parked_nut_height").squeeze(-1)).clamp(min=0.0)
    dz = torch.minimum(dz_round, dz_parked)

    r_reach = 0.1 * _reach(torch.linalg.vector_norm(handle - eef, dim=-1))
    r_grasp = 0.35 * grasp
    r_lift = grasp * (0.35 + 0.15 * _reach(dz, scale=15.0))
    r_hover = r_lift + 0.2 * _reach(torch.linalg.vector_norm(nut[..., :2] - peg_xy, dim=-1))
    shaped = torch.maximum(torch.maximum(r_reach, r_grasp), torch.maximum(r_lift, r_hover))

    near_peg = (torch.abs(nut[..., :2] - peg_xy) < 0.03).all(dim=-1) & (nut[..., 2] < NUT_TABLE_OFFSET_Z + 0.05)
    released = _reach(torch.linalg.vector_norm(eef - nut, dim=-1)) < 0.6
    on_peg = near_peg & released
    return torch.where(on_peg, torch.ones_like(shaped), shaped)


def stack_reward_of_obs(obs: torch.Tensor) -> torch.Tensor:
    """Stack: max(reach + grasp, lift + align, stack) / 2.

    reach 0.25 (1 - tanh(10 d)), grasp 0.25 g; lift 1 if cubeA z > table + 0.04, align
    0.5 (1 - tanh(d_xy(A, B))) when lifted; stack 2 if lifted, touching B and not grasped.
    """
    a, b, eef = _stack(obs, "cubeA_pos"), _stack(obs, "cubeB_pos"), _stack(obs, "robot0_eef_pos")
    grasp, touching = _flag(_stack(obs, "grasp_cubeA")), _flag(_stack(obs, "cubeA_touching_cubeB"))
    r_reach = 0.25 * _reach(torch.linalg.vector_norm(a - eef, dim=-1)) + 0.25 * grasp
    lifted = (a[..., 2] > STACK_TABLE_Z + 0.04).to(obs.dtype)
    r_lift = lifted * (1.0 + 0.5 * _reach(torch.linalg.vector_norm(a[..., :2] - b[..., :2], dim=-1), scale=1.0))
    r_stack = 2.0 * lifted * touching * (1.0 - grasp)
    return torch.maximum(torch.maximum(r_reach, r_lift), r_stack) / 2.0


def _from_next_state(of_obs):
    def reward(states: torch.Tensor | None, actions: torch.Tensor | None, next_states: torch.Tensor) -> torch.Tensor:
        return of_obs(next_states)

    reward.__name__ = of_obs.__name__.replace("_of_obs", "")
    reward.__doc__ = f"reward(states, actions, next_states) = {of_obs.__name__}(next_states).\n\n{of_obs.__doc__}"
    return reward


lift_reward = _from_next_state(lift_reward_of_obs)
door_reward = _from_next_state(door_reward_of_obs)
nut_assembly_round_reward = _from_next_state(nut_assembly_round_reward_of_obs)
stack_reward = _from_next_state(stack_reward_of_obs)

#: task -> reward(states, actions, next_states), for the Panda source observation.
SOURCE_REWARDS = {
    "Lift": lift_reward,
    "Door": door_reward,
    "NutAssemblyRound": nut_assembly_round_reward,
    "Stack": stack_reward,
}
