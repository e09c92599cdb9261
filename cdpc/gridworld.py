"""The correspondence identifiability issue (CII) on a gridworld (paper Fig. 1 and App. A).

Source and target are the same n×n grid. A source state is a cell written in decimal,
(row, col); the target writes the same cell in binary, (01, 10). The agent starts top-left;
the treasure (+0.5, collected once) is bottom-left; the goal (+1) is bottom-right, terminal
and absorbing. Moves are up/down/left/right; a move off the grid stays put. γ = 1.

States are indices `row * size + col` in both domains, so the true target→source
correspondence is the identity permutation. A decoder is a permutation `decoder[s_tar] =
s_src`; an action map is a permutation `action_map[a_tar] = a_src`.

What this module shows, exactly and by learning:
  * `enumerate_decoders`: the dynamics-cycle-consistency loss of DCC over all n! decoders,
    each with its best action bijection. On the 3×3 grid exactly two decoders reach zero:
    the identity and the transpose (the grid's mirror through its main diagonal), which
    swaps the treasure with the top-right corner.
  * `label_pairs` + `preference_consistent`: the preference loss of Eq. 2 tells the two
    apart, because the transpose reverses the order of trajectories that do and do not
    collect the treasure. `preference_only_decoder`: the decoder preferences alone accept
    but dynamics reject (every labelled order kept, DCC loss > 0), so both terms are needed.
  * `transition_errors` / `trajectory_steps`: the DCC loss transition by transition, to
    show where a decoder's dynamics agree with the source's.
  * `policy_dcc_loss`: the paper's policy form of the loss (Eq. 3) for φ_α and φ_β.
  * `train_tabular_decoders`: soft tabular decoders trained by gradient descent with the
    DCC loss alone, or with DCC + L_pref, from many random initialisations.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch
from tqdm import trange

from cdpc.threads import torch_threads

ACTIONS = ("up", "down", "left", "right")
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])
N_ACTIONS = len(ACTIONS)


# ------------------------------------------------------------------------- the MDP


@dataclass(frozen=True)
class GridWorld:
    size: int = 3
    treasure_reward: float = 0.5
    goal_reward: float = 1.0

    def __post_init__(self):
        if not isinstance(self.size, int) or self.size < 2:
            raise ValueError(f"size must be an integer >= 2, got {self.size!r}")

    @property
    def n_states(self) -> int:
        return self.size * self.size

    def index(self, row: int, col: int) -> int:
        return row * self.size + col

    @property
    def start(self) -> int:
        return self.index(0, 0)

    @property
    def treasure(self) -> int:
        return self.index(self.size - 1, 0)

    @property
    def goal(self) -> int:
        return self.index(self.size - 1, self.size - 1)

    @cached_property
    def cells(self) -> np.ndarray:
        """(row, col) of every state, shape [n_states, 2]."""
        return np.array([divmod(s, self.size) for s in range(self.n_states)])

    @cached_property
    def transitions(self) -> np.ndarray:
        """next_state[s, a], shape [n_states, 4]; the goal is absorbing."""
        moved = np.clip(self.cells[:, None, :] + MOVES[None], 0, self.size - 1)
        nxt = moved[..., 0] * self.size + moved[..., 1]
        nxt[self.goal] = self.goal
        return nxt

    @cached_property
    def squared_distances(self) -> np.ndarray:
        """‖cell(x) − cell(y)‖², the state distance in the losses, shape [n, n]."""
        diff = self.cells[:, None, :] - self.cells[None, :, :]
        return (diff**2).sum(-1)

    @property
    def true_decoder(self) -> np.ndarray:
        return np.arange(self.n_states)

    @property
    def transpose_decoder(self) -> np.ndarray:
        """φ_β of App. A: (r, c) → (c, r). Same dynamics, treasure swapped with top-right."""
        return np.array([self.index(c, r) for r, c in self.cells])

    # ---- labels

    def _bits(self) -> int:
        return max(1, int(self.size - 1).bit_length())

    def decimal_label(self, s: int) -> str:
        r, c = self.cells[s]
        return f"({r},{c})"

    def binary_label(self, s: int) -> str:
        r, c = self.cells[s]
        b = self._bits()
        return f"({r:0{b}b},{c:0{b}b})"

    def binary_observation(self, s: int) -> np.ndarray:
        """The target's state as a bit vector (row bits, then column bits)."""
        return np.array([int(ch) for ch in self.binary_label(s) if ch in "01"])

    # ---- returns

    def returns(self, states: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
        """Undiscounted returns of state sequences (…, T): treasure once, goal ends the episode.

        Rewards are collected on visiting a cell (the start counts too) until the first
        visit of the goal, inclusive. `lengths` (…) marks padded sequences; default: full.
        """
        states = np.asarray(states)
        steps = np.arange(states.shape[-1])
        valid = np.ones(states.shape, bool)
        if lengths is not None:
            valid = steps < np.asarray(lengths)[..., None]
        at_goal = (states == self.goal) & valid
        # Alive at t: no goal visit strictly before t.
        alive = np.cumsum(at_goal, axis=-1) - at_goal == 0
        treasure = ((states == self.treasure) & valid & alive).any(-1)
        goal = (at_goal & alive).any(-1)
        return self.treasure_reward * treasure + self.goal_reward * goal


# ------------------------------------------------------------------- trajectories


def rollout(world: GridWorld, actions: list[int] | np.ndarray, start: int | None = None) -> np.ndarray:
    """The state sequence of an action sequence, stopping at the goal."""
    s = world.start if start is None else start
    states = [s]
    for a in actions:
        if s == world.goal:
            break
        s = int(world.transitions[s, a])
        states.append(s)
    return np.array(states)


def paper_trajectory(world: GridWorld) -> np.ndarray:
    """τ of Fig. 1: right along the top row, then down the right column to the goal."""
    n = world.size - 1
    return rollout(world, [ACTIONS.index("right")] * n + [ACTIONS.index("down")] * n)


def self_avoiding_paths(world: GridWorld) -> list[np.ndarray]:
    """Every path from the start to the goal that visits no cell twice (12 on 3×3)."""
    paths: list[np.ndarray] = []

    def extend(path: list[int]) -> None:
        s = path[-1]
        if s == world.goal:
            paths.append(np.array(path))
            return
        for nxt in sorted(set(world.transitions[s].tolist())):
            if nxt not in path:
                extend(path + [nxt])

    extend([world.start])
    return paths


def random_walks(world: GridWorld, count: int, horizon: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Uniform-random-action walks from the start, `horizon` steps or until the goal."""
    return [rollout(world, rng.integers(0, N_ACTIONS, horizon)) for _ in range(count)]


def pad(trajectories: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack ragged state sequences: (states [N, T_max] padded with the last state, lengths [N])."""
    lengths = np.array([len(t) for t in trajectories])
    out = np.empty((len(trajectories), lengths.max()), dtype=np.int64)
    for i, t in enumerate(trajectories):
        out[i, : len(t)] = t
        out[i, len(t) :] = t[-1]
    return out, lengths


def label_pairs(world: GridWorld, trajectories: list[np.ndarray]) -> np.ndarray:
    """Every pair with different true target returns, as rows (preferred, other).

    This is the scripted teacher: the only place the target reward is read. Ties are
    left unlabelled.
    """
    states, lengths = pad(trajectories)
    ret = world.returns(states, lengths)
    i, j = np.nonzero(ret[:, None] > ret[None, :])
    return np.stack([i, j], axis=1)


# ------------------------------------------------------------- exact enumeration


def all_permutations(n: int) -> np.ndarray:
    """Every permutation of range(n), shape [n!, n], in lexicographic order."""
    return np.array(list(itertools.permutations(range(n))), dtype=np.int64)


def dcc_cost_table(world: GridWorld, decoders: np.ndarray) -> np.ndarray:
    """cost[p, a_tar, a_src] = Σ_s ‖T_src(φ_p(s), a_src) − φ_p(T_tar(s, a_tar))‖².

    The DCC loss of decoder p with action map ψ is Σ_a cost[p, a, ψ(a)].
    """
    T = world.transitions
    stepped_in_source = T[decoders]  # [P, n, a_src]: T_src(φ(s), b)
    decoded_target_next = decoders[:, T]  # [P, n, a_tar]: φ(T_tar(s, a))
    dist = world.squared_distances[
        stepped_in_source[:, :, None, :], decoded_target_next[:, :, :, None]
    ]  # [P, n, a_tar, a_src]
    return dist.sum(axis=1)


@dataclass(frozen=True)
class Enumeration:
    decoders: np.ndarray  # [P, n] every decoder
    losses: np.ndarray  # [P] DCC loss with the best action bijection
    action_maps: np.ndarray  # [P, 4] that best bijection

    @property
    def zero_loss(self) -> np.ndarray:
        return np.flatnonzero(self.losses == 0)


def best_action_maps(world: GridWorld, decoders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The DCC loss of each decoder [P, n] with its best of the 4! action bijections.

    Returns (losses [P], action maps [P, 4]); of equally good maps, the first in
    lexicographic order.
    """
    action_maps = all_permutations(N_ACTIONS)  # [24, 4]
    cost = dcc_cost_table(world, decoders)  # [P, 4, 4]
    per_map = cost[:, np.arange(N_ACTIONS)[None, :], action_maps].sum(-1)  # [P, 24]
    best = per_map.argmin(1)
    return per_map[np.arange(len(decoders)), best], action_maps[best]


def enumerate_decoders(world: GridWorld, chunk: int = 40320) -> Enumeration:
    """The DCC loss of every decoder, each with the best of the 4! action bijections."""
    decoders = all_permutations(world.n_states)
    parts = [best_action_maps(world, decoders[lo : lo + chunk]) for lo in range(0, len(decoders), chunk)]
    return Enumeration(decoders, np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))


def dcc_loss(world: GridWorld, decoder: np.ndarray, action_map: np.ndarray) -> int:
    """The same loss for one decoder and action map, written as plain loops (a reference)."""
    total = 0
    for s in range(world.n_states):
        for a in range(N_ACTIONS):
            x = world.transitions[decoder[s], action_map[a]]
            y = decoder[world.transitions[s, a]]
            total += int(world.squared_distances[x, y])
    return total


def transition_errors(world: GridWorld, decoder: np.ndarray, action_map: np.ndarray) -> np.ndarray:
    """‖T_src(φ⁻¹(s), ψ(a)) − φ⁻¹(T_tar(s, a))‖² of every target transition, [n, 4].

    0 where the source, started from the decoded state and given the mapped action, lands
    on the decoded next state; the DCC loss is the sum of this table.
    """
    stepped_in_source = world.transitions[decoder][:, action_map]  # [s, a]: T_src(φ⁻¹(s), ψ(a))
    decoded_target_next = decoder[world.transitions]  # [s, a]: φ⁻¹(T_tar(s, a))
    return world.squared_distances[stepped_in_source, decoded_target_next]


def trajectory_steps(world: GridWorld, decoder: np.ndarray, action_map: np.ndarray,
                     trajectory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The target action and the DCC error of each step (s, s′) of a target trajectory.

    A trajectory stores states only; where several actions make a step (two walls at a
    corner), the one the decoder explains best is taken. Returns (actions, errors), each
    [len(trajectory) − 1]; error 0 means the source dynamics can make the decoded step.
    """
    trajectory = np.asarray(trajectory)
    here, there = trajectory[:-1], trajectory[1:]
    makes_step = world.transitions[here] == there[:, None]  # [steps, 4]
    if not makes_step.any(1).all():
        t = int(np.flatnonzero(~makes_step.any(1))[0])
        raise ValueError(f"not a trajectory of the grid: no action takes state {here[t]} to {there[t]} (step {t})")
    errors = np.where(makes_step, transition_errors(world, decoder, action_map)[here], np.iinfo(np.int64).max)
    actions = errors.argmin(1)
    return actions, errors[np.arange(len(actions)), actions]


def decoded_returns(world: GridWorld, decoders: np.ndarray, trajectories: list[np.ndarray]) -> np.ndarray:
    """The source return of each trajectory decoded by each decoder: decoders [P, n] → [P, N]."""
    states, lengths = pad(trajectories)
    return world.returns(np.asarray(decoders)[:, states], lengths)


def preference_consistent(world: GridWorld, decoders: np.ndarray, trajectories: list[np.ndarray], pairs: np.ndarray) -> np.ndarray:
    """Whether each decoder keeps the order of every labelled pair under the source reward.

    decoders [P, n] → bool [P]. This is what minimising Eq. 2 asks of a decoder.
    """
    returns = decoded_returns(world, decoders, trajectories)  # [P, N]
    return (returns[:, pairs[:, 0]] > returns[:, pairs[:, 1]]).all(axis=1)


def hard_preference_loss(world: GridWorld, decoder: np.ndarray, trajectories: list[np.ndarray], pairs: np.ndarray) -> float:
    """Eq. 2 for one (hard) decoder: `preference_loss` of its decoded source returns."""
    returns = torch.as_tensor(decoded_returns(world, decoder[None], trajectories), dtype=torch.float64)
    return float(preference_loss(returns, pairs)[0])


def preference_only_decoder(enumeration: Enumeration, consistent: np.ndarray) -> int:
    """The decoder preferences alone would accept but dynamics reject: its index in `enumeration`.

    consistent: `preference_consistent` of every enumerated decoder. Of those that keep
    every labelled order and have a DCC loss above zero, the one with the smallest loss
    (the first in lexicographic order on a tie): the most convincing impostor, which only
    L_dcc can rule out.
    """
    candidates = np.flatnonzero(np.asarray(consistent, bool) & (enumeration.losses > 0))
    if len(candidates) == 0:
        raise ValueError("no decoder keeps every labelled order with a DCC loss above zero")
    return int(candidates[np.argmin(enumeration.losses[candidates])])


def random_decoder(world: GridWorld, seed: int) -> np.ndarray:
    """A uniformly random decoder (permutation of the states), reproducible from `seed`."""
    return np.random.default_rng(seed).permutation(world.n_states)


# ------------------------------------------------------ the policy form (Eq. 3)


def optimal_source_policy(world: GridWorld, tie_break_discount: float = 0.99) -> np.ndarray:
    """π_src[s, collected, a]: uniform over the optimal actions of the source MDP.

    The treasure pays once, so the source state seen by the policy includes whether it has
    been collected. With γ = 1 and no step cost, every action that does not end the
    episode early is optimal; a discount just below 1 breaks those ties towards the
    shortest optimal path, the "well-trained" policy App. A has in mind.
    """
    n = world.n_states
    values = np.zeros((n, 2))
    for _ in range(10 * n):
        q = _q_values(world, values, tie_break_discount)
        values = q.max(-1)
        values[world.goal] = 0.0
    q = _q_values(world, values, tie_break_discount)
    optimal = q >= q.max(-1, keepdims=True) - 1e-9
    return optimal / optimal.sum(-1, keepdims=True)


def _q_values(world: GridWorld, values: np.ndarray, gamma: float) -> np.ndarray:
    nxt = world.transitions  # [n, 4]
    q = np.zeros((world.n_states, 2, N_ACTIONS))
    for collected in (0, 1):
        gets_treasure = (nxt == world.treasure) & (collected == 0)
        reward = world.treasure_reward * gets_treasure + world.goal_reward * (nxt == world.goal)
        next_collected = np.where(gets_treasure, 1, collected)
        future = np.where(nxt == world.goal, 0.0, values[nxt, next_collected])
        q[:, collected] = reward + gamma * future
    return q


def policy_dcc_loss(world: GridWorld, decoder: np.ndarray, trajectory: np.ndarray, policy: np.ndarray) -> float:
    """Eq. 3 on one target trajectory: E_{a∼π_src(φ⁻¹(s))} ‖T_src(φ⁻¹(s), a) − φ⁻¹(s′)‖²."""
    decoded = decoder[trajectory]
    collected = np.maximum.accumulate(decoded == world.treasure).astype(int)
    total = 0.0
    for t in range(len(decoded) - 1):
        x, y = decoded[t], decoded[t + 1]
        probs = policy[x, collected[t]]
        total += float((probs * world.squared_distances[world.transitions[x], y]).sum())
    return total


# ---------------------------------------------------- learned tabular decoders


@dataclass(frozen=True)
class LearnedDecoders:
    """Soft decoders from many random initialisations, trained with one objective."""

    decoder_probs: np.ndarray  # [R, n_tar, n_src]
    action_probs: np.ndarray  # [R, 4, 4]
    loss_history: np.ndarray  # [steps, R] total loss
    final_dcc_loss: np.ndarray  # [R]

    @property
    def hard_decoders(self) -> np.ndarray:
        return self.decoder_probs.argmax(-1)


def classify_decoder(world: GridWorld, decoder: np.ndarray) -> str:
    """'true correspondence', 'CII twin (transpose)' or 'other'."""
    if np.array_equal(decoder, world.true_decoder):
        return "true correspondence"
    if np.array_equal(decoder, world.transpose_decoder):
        return "CII twin (transpose)"
    return "other"


def soft_dcc_loss(world: GridWorld, decoder_probs: torch.Tensor, action_probs: torch.Tensor) -> torch.Tensor:
    """The DCC loss for soft maps, per run [R]: its expectation when the maps are sampled.

    P[r, s, x] = p(φ⁻¹(s) = x), Q[r, a, b] = p(ψ(a) = b). Stepping the source from the
    decoded state lands in y with prob Σ_x Σ_b P[s,x] Q[a,b] 1[T_src(x, b) = y]; decoding
    the target's next state gives y′ ∼ P[T_tar(s, a)]. The loss is E‖cell(y) − cell(y′)‖²,
    averaged over (s, a): at a hard decoder it is the enumeration's loss / (n·4). (A squared
    distance between the two distributions would instead be smallest for near-uniform
    decoders, which every run then drifts to.)
    """
    n = world.n_states
    T = torch.as_tensor(world.transitions)
    step_onehot = torch.nn.functional.one_hot(T, n).to(decoder_probs.dtype)  # [x, b, y]
    stepped = torch.einsum("rsx,rab,xby->rsay", decoder_probs, action_probs, step_onehot)
    decoded_next = decoder_probs[:, T, :]  # [r, s, a, y']
    distance = torch.as_tensor(world.squared_distances, dtype=decoder_probs.dtype)
    return torch.einsum("rsay,yz,rsaz->r", stepped, distance, decoded_next) / (n * N_ACTIONS)


def marginal_loss(decoder_probs: torch.Tensor) -> torch.Tensor:
    """How far the decoded state distribution is from the source's (uniform), per run [R].

    Stands in for DCC's adversarial term: without it, decoding every state to the
    absorbing goal has zero cycle loss.
    """
    n = decoder_probs.shape[-1]
    marginal = decoder_probs.mean(1)
    return n * ((marginal - 1.0 / n) ** 2).sum(-1)


def soft_returns(world: GridWorld, decoder_probs: torch.Tensor, states: np.ndarray, lengths: np.ndarray) -> torch.Tensor:
    """Expected source return of each decoded trajectory, [R, N], differentiable in P.

    Each step is decoded independently from P. The goal pays at step t if it is decoded
    there and at no step before (the episode ends at the goal); the treasure pays at t if
    it is decoded there and neither it nor the goal at any step before (it pays once).
    Both "at no step before" are products over the earlier steps, so the whole recursion
    is two cumulative products. At a hard decoder this equals `GridWorld.returns` of the
    decoded states. Padded steps decode to neither cell, so they change nothing.
    """
    probs = decoder_probs[:, torch.as_tensor(states), :]  # [R, N, T, n]
    valid = torch.as_tensor(np.arange(states.shape[1])[None, :] < lengths[:, None], dtype=probs.dtype)
    p_goal = probs[..., world.goal] * valid
    p_treasure = probs[..., world.treasure] * valid
    alive = _product_before(1.0 - p_goal)  # no goal before t
    alive_without_treasure = _product_before(1.0 - p_goal - p_treasure)  # neither before t
    return (world.goal_reward * (alive * p_goal).sum(-1)
            + world.treasure_reward * (alive_without_treasure * p_treasure).sum(-1))


def _product_before(factors: torch.Tensor) -> torch.Tensor:
    """Π_{u<t} factors[..., u] for every t (1 at t = 0): an exclusive cumulative product."""
    inclusive = torch.cumprod(factors, dim=-1)
    return torch.cat([torch.ones_like(inclusive[..., :1]), inclusive[..., :-1]], dim=-1)


def preference_loss(returns: torch.Tensor, pairs: np.ndarray) -> torch.Tensor:
    """Eq. 2, per run [R]: mean of log(1 + exp(R(τ_j) − R(τ_i))) over pairs τ_i ≻ τ_j."""
    i, j = torch.as_tensor(pairs[:, 0]), torch.as_tensor(pairs[:, 1])
    return torch.nn.functional.softplus(returns[:, j] - returns[:, i]).mean(-1)


def row_entropy(probs: torch.Tensor) -> torch.Tensor:
    """Σ over rows of each row's entropy, per run [R]."""
    return -(probs * probs.clamp_min(1e-12).log()).sum((-1, -2))


def train_tabular_decoders(
    world: GridWorld,
    trajectories: list[np.ndarray],
    pairs: np.ndarray,
    *,
    use_preferences: bool,
    n_inits: int,
    steps: int,
    lr: float,
    init_scale: float,
    dcc_weight: float,
    marginal_weight: float,
    entropy_start: float,
    anneal_fraction: float,
    seed: int,
    progress: bool = False,
) -> LearnedDecoders:
    """Train n_inits soft decoders at once (a batch of runs) by Adam on one objective.

    use_preferences=False: β1·L_dcc + marginal term (DCC, unsupervised).
    use_preferences=True:  L_pref + β1·L_dcc + marginal term (CDPC, Eq. 5 without L_rec,
    which a bijective tabular decoder does not need).

    Matching a graph to itself by gradient descent is riddled with poor local minima
    (most runs end in a non-bijective "other" map). Deterministic annealing fixes that:
    an entropy bonus, `entropy_start` at step 0 and falling linearly to 0 at
    `anneal_fraction` of the steps, keeps the maps soft until the losses have shaped
    them. The objectives are compared under the same schedule.
    """
    with torch_threads(1):  # the tensors are tiny: a second thread is 10-25x slower here
        gen = torch.Generator().manual_seed(seed)
        n = world.n_states
        dtype = torch.float64
        decoder_logits = (init_scale * torch.randn(n_inits, n, n, generator=gen, dtype=dtype)).requires_grad_()
        action_logits = (init_scale * torch.randn(n_inits, N_ACTIONS, N_ACTIONS, generator=gen, dtype=dtype)).requires_grad_()
        optimiser = torch.optim.Adam([decoder_logits, action_logits], lr=lr)
        states, lengths = pad(trajectories)
        history = np.empty((steps, n_inits))
        label = "CDPC (L_pref + L_dcc)" if use_preferences else "DCC (L_dcc)"
        anneal_steps = max(1.0, anneal_fraction * steps)
        for step in trange(steps, desc=f"gridworld {label}", disable=not progress, leave=False):
            P = decoder_logits.softmax(-1)
            Q = action_logits.softmax(-1)
            loss = dcc_weight * soft_dcc_loss(world, P, Q) + marginal_weight * marginal_loss(P)
            if use_preferences:
                loss = loss + preference_loss(soft_returns(world, P, states, lengths), pairs)
            history[step] = loss.detach().numpy()
            temperature = entropy_start * max(0.0, 1.0 - step / anneal_steps)
            objective = loss - temperature * (row_entropy(P) + row_entropy(Q)) / n
            optimiser.zero_grad()
            objective.sum().backward()  # runs are independent: the sum's gradient is each run's own
            optimiser.step()
        with torch.no_grad():
            P, Q = decoder_logits.softmax(-1), action_logits.softmax(-1)
            return LearnedDecoders(
                decoder_probs=P.numpy(),
                action_probs=Q.numpy(),
                loss_history=history,
                final_dcc_loss=soft_dcc_loss(world, P, Q).numpy(),
            )
