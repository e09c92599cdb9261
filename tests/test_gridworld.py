"""The CII gridworld: MDP, encodings, the DCC loss, enumeration, preferences, learning."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from cdpc import gridworld as g

UP, DOWN, LEFT, RIGHT = range(4)


@pytest.fixture(scope="module")
def world():
    return g.GridWorld(size=3)


@pytest.fixture(scope="module")
def enumeration(world):
    return g.enumerate_decoders(world)


# ------------------------------------------------------------------ the MDP


def test_transitions_move_stay_at_walls_and_absorb_at_goal(world):
    T = world.transitions
    assert T[world.index(0, 0), RIGHT] == world.index(0, 1)
    assert T[world.index(0, 0), DOWN] == world.index(1, 0)
    assert T[world.index(0, 0), UP] == world.index(0, 0)  # off the grid: stay
    assert T[world.index(0, 0), LEFT] == world.index(0, 0)
    assert T[world.index(1, 1), UP] == world.index(0, 1)
    assert T[world.index(2, 1), RIGHT] == world.goal
    assert (T[world.goal] == world.goal).all()  # terminal and absorbing


def test_encodings_are_binary_and_decimal_of_the_same_cell(world):
    assert world.decimal_label(world.index(1, 2)) == "(1,2)"
    assert world.binary_label(world.index(1, 2)) == "(01,10)"
    assert world.binary_label(world.goal) == "(10,10)"
    assert world.binary_observation(world.index(2, 1)).tolist() == [1, 0, 0, 1]
    assert len({world.binary_label(s) for s in range(world.n_states)}) == world.n_states


def test_returns_count_treasure_once_and_stop_at_goal(world):
    t = world.treasure
    assert world.returns(np.array([0, 3, t, t, 7, 8])) == 1.5  # treasure twice counts once
    assert world.returns(np.array([0, 1, 2, 5, 8])) == 1.0
    assert world.returns(np.array([0, 1, 8, t])) == 1.0  # nothing after the goal counts
    assert world.returns(np.array([0, 1, 4])) == 0.0
    padded, lengths = g.pad([np.array([0, 3, t]), np.array([0, 1])])
    assert world.returns(padded, lengths).tolist() == [0.5, 0.0]


def test_paper_trajectory_and_its_two_decodings(world):
    tau = g.paper_trajectory(world)
    assert [world.binary_label(s) for s in tau] == ["(00,00)", "(00,01)", "(00,10)", "(01,10)", "(10,10)"]
    assert world.returns(world.true_decoder[tau]) == 1.0
    assert world.returns(world.transpose_decoder[tau]) == 1.5
    assert [world.decimal_label(s) for s in world.transpose_decoder[tau]] == ["(0,0)", "(1,0)", "(2,0)", "(2,1)", "(2,2)"]


# ----------------------------------------------------------- the DCC loss


def test_dcc_loss_zero_on_true_correspondence_and_transpose(world):
    identity_actions = np.arange(4)
    swapped = np.array([LEFT, RIGHT, UP, DOWN])  # transpose: up<->left, down<->right
    assert g.dcc_loss(world, world.true_decoder, identity_actions) == 0
    assert g.dcc_loss(world, world.transpose_decoder, swapped) == 0
    assert g.dcc_loss(world, world.transpose_decoder, identity_actions) > 0


def test_dcc_loss_nonzero_on_wrong_correspondences(world):
    swap_two = world.true_decoder.copy()
    swap_two[[1, 4]] = swap_two[[4, 1]]
    vertical_flip = np.array([world.index(2 - r, c) for r, c in world.cells])  # moves the goal
    for decoder in (swap_two, vertical_flip):
        best = min(g.dcc_loss(world, decoder, np.array(m)) for m in itertools.permutations(range(4)))
        assert best > 0


def test_enumeration_finds_exactly_identity_and_transpose(world, enumeration):
    assert len(enumeration.decoders) == 362880
    zero = enumeration.decoders[enumeration.zero_loss]
    assert len(zero) == 2
    assert {tuple(d) for d in zero} == {tuple(world.true_decoder), tuple(world.transpose_decoder)}
    for p in enumeration.zero_loss:
        assert g.dcc_loss(world, enumeration.decoders[p], enumeration.action_maps[p]) == 0


def test_enumeration_matches_brute_force_on_a_smaller_grid():
    small = g.GridWorld(size=2)
    vectorised = g.enumerate_decoders(small)
    for decoder, loss in zip(vectorised.decoders, vectorised.losses):
        brute = min(g.dcc_loss(small, decoder, np.array(m)) for m in itertools.permutations(range(4)))
        assert loss == brute
    # On 2x2 the goal (absorbing) and the start are fixed; the transpose is the only twin.
    assert len(vectorised.zero_loss) == 2


def test_enumeration_spot_checks_random_decoders_on_3x3(world, enumeration):
    rng = np.random.default_rng(0)
    for p in rng.integers(0, len(enumeration.decoders), 20):
        brute = min(g.dcc_loss(world, enumeration.decoders[p], np.array(m)) for m in itertools.permutations(range(4)))
        assert enumeration.losses[p] == brute


# ----------------------------------------------------------- preferences


def test_self_avoiding_paths(world):
    paths = g.self_avoiding_paths(world)
    assert len(paths) == 12
    for path in paths:
        assert path[0] == world.start and path[-1] == world.goal
        assert len(set(path.tolist())) == len(path)
        assert all(nxt in world.transitions[s] for s, nxt in zip(path[:-1], path[1:]))


def test_labels_follow_true_return_and_skip_ties(world):
    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    padded, lengths = g.pad(paths)
    ret = world.returns(padded, lengths)
    assert (ret[pairs[:, 0]] > ret[pairs[:, 1]]).all()
    n_high, n_low = (ret == 1.5).sum(), (ret == 1.0).sum()
    assert len(pairs) == n_high * n_low


def test_only_the_true_correspondence_is_preference_consistent(world, enumeration):
    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    zero = enumeration.decoders[enumeration.zero_loss]
    consistent = g.preference_consistent(world, zero, paths, pairs)
    assert consistent.sum() == 1
    assert np.array_equal(zero[consistent][0], world.true_decoder)


def test_random_walk_trajectories_are_reproducible(world):
    a = g.random_walks(world, 5, 8, np.random.default_rng(3))
    b = g.random_walks(world, 5, 8, np.random.default_rng(3))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


# ----------------------------------------------------- the policy form (Eq. 3)


def test_optimal_source_policy_goes_for_the_treasure_first(world):
    policy = g.optimal_source_policy(world)
    assert policy[world.start, 0, DOWN] == 1.0
    assert policy[world.index(1, 2), 0, DOWN] == 0.0  # not into the goal before the treasure
    assert policy[world.index(1, 2), 1, DOWN] == 1.0  # straight in once it is collected
    np.testing.assert_allclose(policy.sum(-1), 1.0)


def test_policy_form_prefers_the_decoder_that_decodes_to_optimal_behaviour(world):
    tau = g.paper_trajectory(world)
    policy = g.optimal_source_policy(world)
    assert g.policy_dcc_loss(world, world.transpose_decoder, tau, policy) == 0.0
    assert g.policy_dcc_loss(world, world.true_decoder, tau, policy) == pytest.approx(8.0)


# ------------------------------------------------------- soft (learned) losses


def _one_hot(decoder: np.ndarray, n: int) -> torch.Tensor:
    return torch.nn.functional.one_hot(torch.as_tensor(decoder), n).double()[None]


def test_soft_losses_equal_the_hard_ones_at_one_hot_maps(world, enumeration):
    rng = np.random.default_rng(1)
    paths = g.self_avoiding_paths(world)
    padded, lengths = g.pad(paths)
    for p in [*enumeration.zero_loss, *rng.integers(0, len(enumeration.decoders), 5)]:
        decoder, actions = enumeration.decoders[p], enumeration.action_maps[p]
        P, Q = _one_hot(decoder, 9), _one_hot(actions, 4)
        soft = g.soft_dcc_loss(world, P, Q).item()
        assert soft == pytest.approx(g.dcc_loss(world, decoder, actions) / (9 * 4))
        np.testing.assert_allclose(g.soft_returns(world, P, padded, lengths)[0].numpy(), world.returns(decoder[padded], lengths))
        assert g.marginal_loss(P).item() == pytest.approx(0.0)


def test_marginal_loss_penalises_collapse(world):
    collapsed = _one_hot(np.full(9, world.goal), 9)
    assert g.marginal_loss(collapsed).item() > 1.0


def test_preference_loss_prefers_consistent_decoders(world):
    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    padded, lengths = g.pad(paths)
    losses = [
        g.preference_loss(g.soft_returns(world, _one_hot(d, 9), padded, lengths), pairs).item()
        for d in (world.true_decoder, world.transpose_decoder)
    ]
    assert losses[0] < losses[1]


# ------------------------------------------------------------------- learning


def test_learning_is_deterministic_for_a_seed(world):
    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    args = dict(use_preferences=True, n_inits=3, steps=50, lr=0.05, init_scale=1.0, dcc_weight=10.0,
                marginal_weight=10.0, entropy_start=30.0, anneal_fraction=0.7, seed=7)
    a = g.train_tabular_decoders(world, paths, pairs, **args)
    b = g.train_tabular_decoders(world, paths, pairs, **args)
    np.testing.assert_array_equal(a.decoder_probs, b.decoder_probs)


def test_bad_grid_size_raises():
    with pytest.raises(ValueError, match="size"):
        g.GridWorld(size=1)


def test_soft_returns_are_the_expected_return_of_independently_decoded_steps(world):
    """Against brute force: every decoded sequence of a short trajectory, weighted by its probability."""
    rng = np.random.default_rng(2)
    probs = torch.as_tensor(rng.dirichlet(np.full(9, 0.5), size=9))[None]  # soft decoder [1, n_tar, n_src]
    paths = [np.array([0, 3, 6, 7]), np.array([0, 1, 2]), np.array([0, 3, 6, 7, 8])]
    padded, lengths = g.pad(paths)
    soft = g.soft_returns(world, probs, padded, lengths)[0].numpy()
    for path, value in zip(paths, soft):
        sequences = np.array(list(itertools.product(range(9), repeat=len(path))))  # every decoding
        weights = probs[0].numpy()[path, sequences].prod(-1)
        assert value == pytest.approx((weights * world.returns(sequences)).sum())


# ------------------------------------------------ transition by transition


def test_transition_errors_sum_to_the_dcc_loss(world, enumeration):
    rng = np.random.default_rng(4)
    for p in [*enumeration.zero_loss, *rng.integers(0, len(enumeration.decoders), 5)]:
        decoder, actions = enumeration.decoders[p], enumeration.action_maps[p]
        errors = g.transition_errors(world, decoder, actions)
        assert errors.shape == (9, 4)
        assert errors.sum() == g.dcc_loss(world, decoder, actions) == enumeration.losses[p]


def test_best_action_maps_give_the_transpose_its_swapped_moves(world):
    losses, maps = g.best_action_maps(world, np.stack([world.true_decoder, world.transpose_decoder]))
    assert losses.tolist() == [0, 0]
    assert maps.tolist() == [[UP, DOWN, LEFT, RIGHT], [LEFT, RIGHT, UP, DOWN]]


def test_trajectory_steps_recover_the_actions_and_find_broken_steps(world):
    tau = g.paper_trajectory(world)
    actions, errors = g.trajectory_steps(world, world.transpose_decoder, np.array([LEFT, RIGHT, UP, DOWN]), tau)
    assert actions.tolist() == [RIGHT, RIGHT, DOWN, DOWN] and errors.tolist() == [0, 0, 0, 0]
    # A wall bump at the start: up and left both stay; either explains it under the identity.
    actions, errors = g.trajectory_steps(world, world.true_decoder, np.arange(4), np.array([0, 0, 1]))
    assert actions.tolist() == [UP, RIGHT] and errors.tolist() == [0, 0]
    swap_two = world.true_decoder.copy()
    swap_two[[1, 4]] = swap_two[[4, 1]]
    _, errors = g.trajectory_steps(world, swap_two, np.arange(4), tau)
    assert errors[0] > 0
    with pytest.raises(ValueError, match="no action takes state 0 to 8"):
        g.trajectory_steps(world, world.true_decoder, np.arange(4), np.array([0, 8]))


def test_preference_only_decoder_keeps_every_order_but_breaks_the_dynamics(world, enumeration):
    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    consistent = g.preference_consistent(world, enumeration.decoders, paths, pairs)
    index = g.preference_only_decoder(enumeration, consistent)
    assert consistent[index] and enumeration.losses[index] > 0
    assert enumeration.losses[index] == enumeration.losses[consistent & (enumeration.losses > 0)].min()
    with pytest.raises(ValueError, match="DCC loss above zero"):
        g.preference_only_decoder(enumeration, enumeration.losses == 0)


def test_random_decoder_is_a_seeded_permutation(world):
    a, b = g.random_decoder(world, 3), g.random_decoder(world, 3)
    assert np.array_equal(a, b) and sorted(a.tolist()) == list(range(9))
    assert not np.array_equal(a, g.random_decoder(world, 4))


def test_hard_preference_loss_is_eq2_on_decoded_returns(world):
    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    padded, lengths = g.pad(paths)
    returns = world.returns(world.transpose_decoder[padded], lengths)
    expected = np.log1p(np.exp(returns[pairs[:, 1]] - returns[pairs[:, 0]])).mean()
    assert g.hard_preference_loss(world, world.transpose_decoder, paths, pairs) == pytest.approx(expected)


# --------------------------------------------------------- the explorer


@pytest.fixture(scope="module")
def lesson(world, enumeration):
    """The notebook's teaching setting: the labelled paths and pairs, the explorer's four decoders."""
    from cdpc import gridworld_explorer as gx

    paths = g.self_avoiding_paths(world)
    pairs = g.label_pairs(world, paths)
    consistent = g.preference_consistent(world, enumeration.decoders, paths, pairs)
    impostor = enumeration.decoders[g.preference_only_decoder(enumeration, consistent)]
    return paths, pairs, gx.explorer_decodings(world, paths, pairs, impostor, seed=0)


def test_explorer_decodings_are_the_four_promised(world, lesson):
    from cdpc import gridworld_explorer as gx

    paths, pairs, decodings = lesson
    assert tuple(decodings) == gx.DECODER_CHOICES == ("truth", "transpose", "preference-consistent", "random")
    assert np.array_equal(decodings["truth"].decoder, world.true_decoder)
    assert np.array_equal(decodings["transpose"].decoder, world.transpose_decoder)
    assert decodings["truth"].dcc_loss == decodings["transpose"].dcc_loss == 0
    assert decodings["truth"].pairs_kept == decodings["preference-consistent"].pairs_kept == len(pairs)
    assert decodings["transpose"].pairs_kept < len(pairs)
    assert decodings["preference-consistent"].dcc_loss > 0
    assert np.array_equal(decodings["random"].decoder, g.random_decoder(world, 0))


def test_summary_line_gives_source_return_and_dcc_loss(world, lesson):
    from cdpc import gridworld_explorer as gx

    _, _, decodings = lesson
    tau = g.paper_trajectory(world)
    assert gx.summary_line(world, decodings["truth"], tau) == "source return: 1, DCC loss: 0"
    assert gx.summary_line(world, decodings["transpose"], tau) == "source return: 1.5, DCC loss: 0"
    impostor = decodings["preference-consistent"]
    assert gx.summary_line(world, impostor, tau) == (
        f"source return: {world.returns(impostor.decoder[tau]):g}, DCC loss: {impostor.dcc_loss}")


def test_transition_table_shows_the_transpose_consistent_everywhere(world, lesson):
    from cdpc import gridworld_explorer as gx

    _, _, decodings = lesson
    tau = g.paper_trajectory(world)
    steps = gx.transition_table(world, decodings["transpose"], tau)
    assert steps["a"].tolist() == ["right", "right", "down", "down"]
    assert steps["ψ(a)"].tolist() == ["down", "down", "right", "right"]
    assert (steps["T_src(φ⁻¹(s), ψ(a))"] == steps["φ⁻¹(s′)"]).all() and steps["source can make it"].all()
    assert len(gx.transition_table(world, decodings["transpose"])) == 36
    assert gx.transition_table(world, decodings["transpose"])["source can make it"].all()
    impostor = gx.transition_table(world, decodings["preference-consistent"])
    assert impostor["squared distance"].sum() == decodings["preference-consistent"].dcc_loss


def test_pair_table_finds_the_pairs_the_transpose_gets_wrong(world, lesson):
    from cdpc import gridworld_explorer as gx

    paths, pairs, decodings = lesson
    table = gx.pair_table(world, decodings["transpose"], paths, pairs)
    assert (table["target return τ_i"] > table["target return τ_j"]).all()
    assert set(table["verdict"]) == {"kept", "tied", "reversed"}
    assert (gx.pair_table(world, decodings["truth"], paths, pairs)["verdict"] == "kept").all()
    reversed_pair = table[table["verdict"] == "reversed"].iloc[0]
    rows = gx.describe_pair(world, decodings["transpose"], paths, (reversed_pair["i"], reversed_pair["j"]))
    assert rows["target return"].iloc[0] > rows["target return"].iloc[1]
    assert rows["source return"].iloc[0] < rows["source return"].iloc[1]


def _widgets(box) -> dict:
    """The explorer's widgets by description, and its Output."""
    import ipywidgets as widgets

    found, stack = {}, [box]
    while stack:
        widget = stack.pop()
        stack.extend(getattr(widget, "children", ()))
        if isinstance(widget, widgets.Output):
            found["output"] = widget
        elif getattr(widget, "description", ""):
            found[widget.description] = widget
    return found


def test_explorer_renders_at_once_and_on_every_change(world, lesson):
    import re

    import ipywidgets as widgets
    import matplotlib.pyplot as plt

    from cdpc import gridworld_explorer as gx

    open_before = set(plt.get_fignums())  # other tests' figures, in the same process
    paths, pairs, decodings = lesson
    parts = _widgets(gx.explorer(world, decodings, paths, pairs, trajectory=2))
    assert isinstance(parts["decoder"], widgets.Dropdown) and parts["decoder"].options == gx.DECODER_CHOICES
    assert isinstance(parts["trajectory"], widgets.Dropdown)

    def shown():
        text, image = parts["output"].outputs
        assert image["output_type"] == "display_data" and image["data"]["image/png"].startswith("iVBOR")  # a PNG
        return text["text"]

    first = shown()
    assert first.splitlines()[0] == gx.summary_line(world, decodings["truth"], paths[2])
    parts["decoder"].value = "random"
    assert shown().splitlines()[0] == gx.summary_line(world, decodings["random"], paths[2]) != first.splitlines()[0]
    parts["trajectory"].value = 0
    assert shown().splitlines()[0] == gx.summary_line(world, decodings["random"], paths[0])
    assert re.fullmatch(r"source return: [\d.]+, DCC loss: [\d.]+", shown().splitlines()[0])
    assert set(plt.get_fignums()) <= open_before  # every figure of the explorer closed
