"""The gridworld notebook's teaching views: a decoder at work, in tables and interactively.

A decoder here is a target→source permutation with the action map that explains the
target's moves best (`gridworld.best_action_maps`). The views:

  * `transition_table`: the DCC loss transition by transition (target step, decoded step,
    whether the source can make it);
  * `pair_table` / `describe_pair`: what a decoder does to the teacher's labelled pairs
    (order kept, tied or reversed under the source reward);
  * `explorer`: an ipywidgets view to pick one of four decoders and a target trajectory
    and see the decoded path on the grid, its source return and the decoder's DCC loss.
    `summary_line` is its first text line, so it can be checked without a browser.
"""

from __future__ import annotations

import base64
import io
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from cdpc import gridworld, plots
from cdpc.gridworld import ACTIONS, GridWorld

ARROWS = {"up": "↑", "down": "↓", "left": "←", "right": "→"}
DECODER_CHOICES = ("truth", "transpose", "preference-consistent", "random")
# one colour per decoder in every figure (the transpose is φ_β of Fig. 1)
DECODER_COLORS = {"truth": "#0072B2", "transpose": "#D55E00", "φ_β": "#D55E00", "preference-consistent": "#CC79A7",
                  "random": "#56B4E9"}


@dataclass(frozen=True)
class Decoding:
    """A decoder, its best action map and what the two losses say about it."""

    name: str
    decoder: np.ndarray  # [n] source state of each target state
    action_map: np.ndarray  # [4] source action of each target action
    dcc_loss: int  # Σ over all (s, a) of the squared cell distance, with this action map
    preference_loss: float  # Eq. 2 over the labelled pairs
    pairs_kept: int  # labelled pairs whose order the decoded source returns keep (strictly)


def make_decoding(world: GridWorld, name: str, decoder: np.ndarray, trajectories: list[np.ndarray],
                  pairs: np.ndarray) -> Decoding:
    """Score one decoder under both losses, with its best action map."""
    decoder = np.asarray(decoder)
    losses, action_maps = gridworld.best_action_maps(world, decoder[None])
    returns = gridworld.decoded_returns(world, decoder[None], trajectories)[0]
    return Decoding(
        name=name, decoder=decoder, action_map=action_maps[0], dcc_loss=int(losses[0]),
        preference_loss=gridworld.hard_preference_loss(world, decoder, trajectories, pairs),
        pairs_kept=int((returns[pairs[:, 0]] > returns[pairs[:, 1]]).sum()),
    )


def explorer_decodings(world: GridWorld, trajectories: list[np.ndarray], pairs: np.ndarray,
                       preference_only: np.ndarray, seed: int) -> dict[str, Decoding]:
    """The explorer's four decoders, keyed by DECODER_CHOICES.

    truth: the identity. transpose: (r, c) → (c, r), DCC's twin. preference-consistent:
    `preference_only`, a decoder that keeps every labelled order with a DCC loss above zero
    (`gridworld.preference_only_decoder` finds one). random: a permutation from `seed`.
    """
    decoders = {
        "truth": world.true_decoder,
        "transpose": world.transpose_decoder,
        "preference-consistent": preference_only,
        "random": gridworld.random_decoder(world, seed),
    }
    return {name: make_decoding(world, name, d, trajectories, pairs) for name, d in decoders.items()}


# ------------------------------------------------------------------- text


def path_text(world: GridWorld, states: np.ndarray, encoding: str = "binary") -> str:
    """A path as its cells' labels: '(00,00) → (00,01) → …' (binary: target, decimal: source)."""
    label = world.binary_label if encoding == "binary" else world.decimal_label
    return " → ".join(label(s) for s in states)


def trajectory_label(world: GridWorld, trajectory: np.ndarray) -> str:
    """A target trajectory as its moves and true return, e.g. '→→↓↓ (target return 1)'."""
    actions, _ = gridworld.trajectory_steps(world, world.true_decoder, np.arange(len(ACTIONS)), trajectory)
    moves = "".join(ARROWS[ACTIONS[a]] for a in actions)
    return f"{moves} (target return {world.returns(trajectory):g})"


def summary_line(world: GridWorld, decoding: Decoding, trajectory: np.ndarray) -> str:
    """'source return: R, DCC loss: L': the decoded trajectory's source return, the decoder's DCC loss."""
    source_return = float(world.returns(decoding.decoder[trajectory]))
    return f"source return: {source_return:g}, DCC loss: {decoding.dcc_loss:g}"


def explorer_text(world: GridWorld, decoding: Decoding, trajectory: np.ndarray, n_pairs: int) -> str:
    """The explorer's text: the summary line, then what the decoder does to this trajectory and the pairs."""
    _, errors = gridworld.trajectory_steps(world, decoding.decoder, decoding.action_map, trajectory)
    return "\n".join([
        summary_line(world, decoding, trajectory),
        f"target path:  {path_text(world, trajectory, 'binary')}  (target return {world.returns(trajectory):g},"
        " which only the teacher sees)",
        f"decoded path: {path_text(world, decoding.decoder[trajectory], 'decimal')}",
        f"the source can make {int((errors == 0).sum())} of its {len(errors)} decoded steps"
        f" (their share of the DCC loss: {int(errors.sum())}; red dashed in the figure)",
        f"decoder '{decoding.name}': keeps the order of {decoding.pairs_kept} of {n_pairs} labelled pairs,"
        f" L_pref = {decoding.preference_loss:.3f}",
    ])


# ------------------------------------------------------------------ tables


def transition_table(world: GridWorld, decoding: Decoding, trajectory: np.ndarray | None = None) -> pd.DataFrame:
    """The DCC loss transition by transition: every (s, a) of the target, or a trajectory's steps.

    Columns: the target transition (s, a, s′) in binary; the decoded transition
    (φ⁻¹(s), φ⁻¹(s′)) in decimal; ψ(a) and where the source lands from φ⁻¹(s); the squared
    distance between the two (this transition's share of the DCC loss); whether the source
    can make the decoded step.
    """
    if trajectory is None:
        here = np.repeat(np.arange(world.n_states), len(ACTIONS))
        actions = np.tile(np.arange(len(ACTIONS)), world.n_states)
    else:
        here = np.asarray(trajectory)[:-1]
        actions, _ = gridworld.trajectory_steps(world, decoding.decoder, decoding.action_map, trajectory)
    there = world.transitions[here, actions]
    errors = gridworld.transition_errors(world, decoding.decoder, decoding.action_map)[here, actions]
    source_action = decoding.action_map[actions]
    landed = world.transitions[decoding.decoder[here], source_action]
    return pd.DataFrame({
        "target s": [world.binary_label(s) for s in here],
        "a": [ACTIONS[a] for a in actions],
        "target s′": [world.binary_label(s) for s in there],
        "φ⁻¹(s)": [world.decimal_label(decoding.decoder[s]) for s in here],
        "φ⁻¹(s′)": [world.decimal_label(decoding.decoder[s]) for s in there],
        "ψ(a)": [ACTIONS[b] for b in source_action],
        "T_src(φ⁻¹(s), ψ(a))": [world.decimal_label(s) for s in landed],
        "squared distance": errors,
        "source can make it": errors == 0,
    })


VERDICTS = ("kept", "tied", "reversed")


def pair_table(world: GridWorld, decoding: Decoding, trajectories: list[np.ndarray], pairs: np.ndarray) -> pd.DataFrame:
    """What the decoder does to each labelled pair (τ_i ≻ τ_j): its order kept, tied or reversed.

    Columns: i, j (indices into `trajectories`), their true target returns, their decoded
    source returns, the verdict, and the pair's total length (to pick short examples).
    """
    true = gridworld.decoded_returns(world, world.true_decoder[None], trajectories)[0]
    decoded = gridworld.decoded_returns(world, decoding.decoder[None], trajectories)[0]
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.sign(decoded[i] - decoded[j]).astype(int)  # 1 kept, 0 tied, -1 reversed
    return pd.DataFrame({
        "i": i, "j": j,
        "target return τ_i": true[i], "target return τ_j": true[j],
        "source return φ⁻¹(τ_i)": decoded[i], "source return φ⁻¹(τ_j)": decoded[j],
        "verdict": [VERDICTS[1 - g] for g in gap],
        "length": [len(trajectories[a]) + len(trajectories[b]) for a, b in zip(i, j)],
    })


def describe_pair(world: GridWorld, decoding: Decoding, trajectories: list[np.ndarray], pair: tuple[int, int]) -> pd.DataFrame:
    """One labelled pair, a row per trajectory: its path, true return and order, and its decoding."""
    rows = []
    for role, index in zip(("preferred (τ_i)", "other (τ_j)"), pair):
        trajectory = trajectories[index]
        rows.append({
            "teacher's order": role,
            "target path": path_text(world, trajectory, "binary"),
            "target return": float(world.returns(trajectory)),
            f"decoded by {decoding.name}": path_text(world, decoding.decoder[trajectory], "decimal"),
            "source return": float(world.returns(decoding.decoder[trajectory])),
        })
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ figures


def decoding_panel(world: GridWorld, decoding: Decoding, trajectory: np.ndarray) -> tuple:
    """One decoded panel of `plots.plot_decodings`: (title, decoded path, its broken steps, colour)."""
    _, errors = gridworld.trajectory_steps(world, decoding.decoder, decoding.action_map, trajectory)
    decoded = decoding.decoder[trajectory]
    title = f"decoded by {decoding.name}\nsource return {world.returns(decoded):g}, DCC loss {decoding.dcc_loss:g}"
    return title, decoded, errors > 0, DECODER_COLORS.get(decoding.name)


def decoding_row(world: GridWorld, decodings: list[Decoding], trajectory: np.ndarray, target_title: str):
    """One row of `plots.plot_decodings`: a target trajectory and its decodings."""
    return trajectory, target_title, [decoding_panel(world, d, trajectory) for d in decodings]


def decoding_figure(world: GridWorld, decodings: list[Decoding], trajectory: np.ndarray) -> plt.Figure:
    """A target trajectory and its decoded paths on the source grid, one panel per decoder."""
    target_title = f"target (binary)\ntarget return {world.returns(trajectory):g}"
    return plots.plot_decodings(world, [decoding_row(world, decodings, trajectory, target_title)])


def png_output(fig: plt.Figure) -> dict:
    """A figure as one display_data output (PNG) of an Output widget; closes the figure.

    Built by hand, base64 as in a notebook file, so it needs no IPython display formatter:
    the same content with or without a kernel (and in tests).
    """
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return {"output_type": "display_data", "metadata": {},
            "data": {"image/png": base64.b64encode(buffer.getvalue()).decode("ascii"),
                     "text/plain": "<decoded path on the grid>"}}


# ---------------------------------------------------------------- the widget


def explorer(world: GridWorld, decodings: dict[str, Decoding], trajectories: list[np.ndarray], pairs: np.ndarray,
             trajectory: int = 0, decoder: str = "truth"):
    """Pick a decoder and a target trajectory; see the decoded path, its source return and DCC loss.

    Returns an ipywidgets VBox: a Dropdown `decoder` (DECODER_CHOICES), a Dropdown
    `trajectory` (index into `trajectories`, labelled by its moves) and an Output. On every
    change the Output is replaced by the text (first line: `summary_line`) and the figure,
    written to its `outputs` directly, so it works the same with or without a front end.
    It renders the initial selection at once.
    """
    import ipywidgets as widgets

    decoder_choice = widgets.Dropdown(options=list(DECODER_CHOICES), value=decoder, description="decoder")
    trajectory_choice = widgets.Dropdown(
        options=[(f"τ{k}: {trajectory_label(world, t)}", k) for k, t in enumerate(trajectories)],
        value=trajectory, description="trajectory", layout=widgets.Layout(width="24em"),
    )
    output = widgets.Output()

    def render(_change=None) -> None:
        decoding = decodings[decoder_choice.value]
        states = trajectories[trajectory_choice.value]
        text = explorer_text(world, decoding, states, len(pairs))
        output.outputs = (
            {"output_type": "stream", "name": "stdout", "text": text + "\n"},
            png_output(decoding_figure(world, [decoding], states)),
        )

    decoder_choice.observe(render, names="value")
    trajectory_choice.observe(render, names="value")
    render()
    return widgets.VBox([widgets.HBox([decoder_choice, trajectory_choice]), output])
