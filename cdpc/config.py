"""Parse and validate params.yaml: the one place that knows the parameters' schema.

Every stage validates the whole file before it computes anything, so a typo fails in a
second with one line that names the key, the bad value and what is allowed, and no
output is touched. Library modules never read params.yaml; they take arguments.

Profiles (profiles/<name>.yaml) are partial overrides of params.yaml: `load(path,
profile="smoke")` merges one in before validating.

`check` (run by `make repro` before `dvc repro`) also catches, in one line, what DVC itself
reports unclearly or not at all: a YAML error (file:line:column), an empty file, a top
level that is not a mapping, a key given twice, a string where a list belongs.

    python -m cdpc.config check [params.yaml] [--profile smoke]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import difflib
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable

import yaml

from cdpc.envs.pairs import PAIR_ENV_IDS, PAIR_NAMES, ROBOSUITE_PAIR_NAMES, env_key, task_envs

PROFILES_DIR = "profiles"


class ParamsError(ValueError):
    """A parameter that is missing, misspelled, of the wrong type or out of range; one line."""

    def __init__(self, message: str):
        # Always one line: stages, `check` and cdpc-profile print it as the whole error
        # (a key or a YAML problem could carry a line break).
        super().__init__(" ".join(str(message).splitlines()))


# --------------------------------------------------------------------------- rules


@dataclass(frozen=True)
class Rule:
    """What one parameter must be: a type, a check, and the words for the error."""

    types: tuple[type, ...]
    expected: str
    check: Callable[[Any], bool] = lambda value: True


# numpy's seeding (np.random.seed, which SB3 calls with the experts' and SAC-Off's seeds)
# takes 0 .. 2**32 - 1, torch.manual_seed less than 2**64: every seed key is held to the former.
SEED_MAX = 2**32 - 1


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)  # YAML's true is an int to Python


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def integer(minimum: int = 0) -> Rule:
    return Rule((int,), f"an integer >= {minimum}", lambda v: v >= minimum)


def random_seed() -> Rule:
    return Rule((int,), f"a seed, an integer in [0, {SEED_MAX}]", lambda v: 0 <= v <= SEED_MAX)


def real(minimum: float = 0.0, *, strict: bool = False) -> Rule:
    # .inf passes `>= 0` and every library that takes these (Adam, noise stds, weights), which
    # then trains on inf / nan and exits 0: only finite numbers are allowed.
    if strict:
        return Rule((int, float), f"a finite number > {minimum}", lambda v: math.isfinite(v) and v > minimum)
    return Rule((int, float), f"a finite number >= {minimum}", lambda v: math.isfinite(v) and v >= minimum)


def finite() -> Rule:
    return Rule((int, float), "a finite number", math.isfinite)


def probability() -> Rule:
    return Rule((int, float), "a probability in [0, 1]", lambda v: 0.0 <= v <= 1.0)


def rate() -> Rule:
    return Rule((int, float), "a number in [0, 1)", lambda v: 0.0 <= v < 1.0)


def share() -> Rule:
    return Rule((int, float), "a share in (0, 1]", lambda v: 0.0 < v <= 1.0)


def open_share() -> Rule:
    return Rule((int, float), "a share in (0, 1)", lambda v: 0.0 < v < 1.0)


def shares() -> Rule:
    # The BC-top-X% policies are named by the whole percent (bc_top_10.pt): two shares that
    # round to one percent would overwrite each other's policy and metrics.
    return Rule((list,), "a non-empty list of shares in (0, 1], no two of the same whole percent",
                lambda v: bool(v) and all(_is_number(x) and 0 < x <= 1 for x in v)
                and len({round(100 * x) for x in v}) == len(v))


def noise_scales() -> Rule:
    # Table 3 pairs every noise level with no noise: 0 must be among them
    return Rule((list,), "a list of distinct numbers in [0, 1] that holds 0 (every alpha is paired with 0)",
                lambda v: all(_is_number(x) and 0 <= x <= 1 for x in v) and len(set(v)) == len(v) and 0 in v)


def one_of(*choices: str) -> Rule:
    return Rule((str,), f"one of {', '.join(choices)}", lambda v: v in choices)


# The list rules check every element's type before set(): an unhashable element (a nested
# list) would otherwise raise TypeError instead of the one-line error.
def names_from(choices: tuple[str, ...]) -> Rule:
    return Rule(
        (list,),
        f"a non-empty list of distinct names from: {', '.join(choices)}",
        lambda v: bool(v) and all(isinstance(x, str) and x in choices for x in v) and len(set(v)) == len(v),
    )


def tasks_with_envs() -> Rule:
    """study.tasks: {task: {source: ENV, target: ENV}}, the envs being the pair registry's."""
    def check(value: dict) -> bool:
        return bool(value) and all(name in PAIR_NAMES and entry == task_envs([name])[name]
                                   for name, entry in value.items())
    example = "; ".join(f"{name}: {envs}" for name, envs in task_envs(PAIR_NAMES[:1]).items())
    return Rule((dict,), f"a non-empty mapping of tasks from {', '.join(PAIR_NAMES)} to their envs as "
                         f"cdpc.envs.pairs names them, e.g. {example}", check)


def random_seeds() -> Rule:
    return Rule((list,), f"a non-empty list of distinct integers in [0, {SEED_MAX}] (seeds)",
                lambda v: bool(v) and all(_is_int(x) and 0 <= x <= SEED_MAX for x in v) and len(set(v)) == len(v))


def numbers() -> Rule:
    return Rule((list,), "a non-empty list of distinct finite numbers",
                lambda v: bool(v) and all(_is_number(x) for x in v) and len(set(v)) == len(v))


def positive_ints() -> Rule:
    return Rule((list,), "a non-empty list of integers >= 1",
                lambda v: bool(v) and all(_is_int(x) and x >= 1 for x in v))


def param(rule: Rule, doc: str) -> Any:
    return field(metadata={"rule": rule, "doc": doc})


def subsection(cls: type, doc: str) -> Any:
    """A nested mapping validated by its own dataclass."""
    return field(metadata={"section": cls, "doc": doc})


def mapping_of(keys: tuple[str, ...], value: type | Rule, doc: str) -> Any:
    """A mapping from names in `keys` to values (a Rule) or entries (a section dataclass)."""
    return field(metadata={"mapping": (keys, value), "doc": doc})


# ------------------------------------------------------------------------ sections


@dataclass(frozen=True)
class GridworldParams:
    """The CII gridworld of Fig. 1 / App. A (stage `gridworld`)."""

    seed: int = param(random_seed(), "seed of the random trajectories and decoder initialisations")
    trajectories: str = param(
        one_of("self_avoiding", "random"),
        "labelled target trajectories: every self-avoiding start-to-goal path, or random walks",
    )
    n_random_trajectories: int = param(integer(2), "number of random walks (trajectories: random)")
    random_horizon: int = param(integer(1), "steps of each random walk (trajectories: random)")
    n_inits: int = param(integer(1), "random initialisations of the learned tabular decoder")
    steps: int = param(integer(1), "gradient steps of each learned decoder")
    lr: float = param(real(0.0, strict=True), "Adam learning rate of the learned decoder")
    init_scale: float = param(real(0.0), "std of the random initial decoder logits")
    dcc_weight: float = param(real(0.0), "weight of the dynamics-cycle loss (beta_1 of Eq. 5)")
    marginal_weight: float = param(real(0.0), "weight of the decoded-marginal term (DCC's GAN)")
    entropy_start: float = param(real(0.0), "initial weight of the annealed entropy bonus")
    anneal_fraction: float = param(probability(), "share of the steps over which the bonus falls to 0")


@dataclass(frozen=True)
class StudyParams:
    """Which domain pairs and which learning seeds the MuJoCo/robosuite CDPC stages run."""

    tasks: dict = param(tasks_with_envs(), "domain pairs (cdpc.envs.pair names), each with its source and target "
                                           "env, which DVC reads to give each task's stages its own envs' files")
    seeds: list = param(random_seeds(), "learning seeds of the models, decoder and planner stages "
                                          "(experts and data have their own seeds)")


ROLES = ("source", "target")
SOURCE_ENVS = tuple(dict.fromkeys(env_key(s) for s, _ in PAIR_ENV_IDS.values()))
TARGET_ENVS = tuple(dict.fromkeys(env_key(t) for _, t in PAIR_ENV_IDS.values()))


@dataclass(frozen=True)
class SACParams:
    """SAC for every expert (App. C.2: batch 128, lr 3e-4 for Q, policy and alpha)."""

    batch_size: int = param(integer(1), "minibatch size")
    learning_rate: float = param(real(0.0, strict=True), "Adam learning rate of Q, policy and alpha")
    net_arch: list = param(positive_ints(), "hidden layer widths of actor and critics")
    buffer_size: int = param(integer(1), "replay buffer capacity in transitions")
    learning_starts: int = param(integer(0), "random steps before the first update")
    gamma: float = param(probability(), "discount")
    tau: float = param(share(), "target network soft-update rate")
    train_freq: int = param(integer(1), "env steps between updates")
    gradient_steps: int = param(integer(1), "gradient steps per update")


@dataclass(frozen=True)
class ExpertParams:
    """Training and evaluation of the SAC experts (stage expert@ENV)."""

    seed: int = param(random_seed(), "seed of SAC and of its evaluation episodes")
    eval_every: int = param(integer(1), "env steps between evaluations (the learning curve)")
    eval_episodes: int = param(integer(1), "episodes of each evaluation (deterministic actions)")
    checkpoint_every: int = param(integer(1), "env steps between resumable checkpoints")
    sac: SACParams = subsection(SACParams, "SAC hyperparameters")
    source_steps: dict = mapping_of(SOURCE_ENVS, integer(1), "SAC steps of each source env's expert (pi_src)")
    target_steps: dict = mapping_of(TARGET_ENVS, integer(1), "SAC steps of each target env's expert")


@dataclass(frozen=True)
class DataParams:
    """The datasets: D_tar in each target env, rollouts with rewards in each source env."""

    seed: int = param(random_seed(), "seed of the collection (episode i resets with seed + i)")
    transitions: int = param(integer(1), "size of D_tar in transitions (paper: 5e5)")
    expert_ratio: float = param(probability(), "share of target-expert trajectories in D_tar (alpha)")
    source_transitions: int = param(integer(1), "transitions of source-domain data")
    source_expert_ratio: float = param(probability(), "share of source-expert trajectories")
    max_episode_steps: int = param(integer(0), "cap on an episode's steps in the datasets and in evaluation "
                                                   "(0: the env's own)")


TEACHERS = ("deterministic", "bradley_terry")


@dataclass(frozen=True)
class PreferenceParams:
    """The scripted teacher's labels over pairs of D_tar trajectories."""

    seed: int = param(random_seed(), "seed of pair sampling, stochastic labels and flips")
    n_pairs: int = param(integer(1), "labelled training pairs")
    n_heldout_pairs: int = param(integer(1), "labelled held-out pairs (preference accuracy, App. C.3)")
    heldout_fraction: float = param(open_share(), "share of trajectories reserved for held-out pairs "
                                                  "(< 1; > 0 as there are held-out pairs)")
    teacher: str = param(one_of(*TEACHERS), "how a pair is labelled from true returns")
    temperature: float = param(real(0.0, strict=True), "Bradley-Terry temperature")
    flip_ratio: float = param(probability(), "share of labels flipped (Fig. 10: beta)")
    equal_threshold: float = param(real(0.0), "return gap at or below which a pair is labelled equal")


PLANNERS = ("random_shooting", "cem", "mppi")
NOISE_ON = ("first", "all")  # where the random-shooting noise goes: the first action (authors) or all
DCC_FORMS = ("simulator", "model")


@dataclass(frozen=True)
class TargetModelParams:
    """The learned target models the planner uses, and the learned source model (stage models@)."""

    dynamics_members: int = param(integer(1), "ensemble members of the target dynamics model")
    dynamics_hidden: int = param(integer(1), "width of each hidden layer (authors: 250)")
    dynamics_layers: int = param(integer(1), "hidden layers of each member (authors: 5)")
    dynamics_iterations: int = param(integer(1), "minibatch steps of the dynamics models (target and source)")
    bc_iterations: int = param(integer(1), "minibatch steps of the BC policy")
    bc_top_fraction: float = param(share(), "share of D_tar episodes BC clones, best first by "
                                                           "the preference-fitted ranking (1: all)")
    batch_size: int = param(integer(1), "minibatch size of every model here (authors: 128)")


@dataclass(frozen=True)
class DecoderParams:
    """Training of the state decoder by Eq. 5 (stage decoder@TASK-SEED-VARIANT)."""

    iterations: int = param(integer(1), "Adam steps (authors: 500)")
    batch_pairs: int = param(integer(1), "labelled pairs per step (authors: 32)")
    lr: float = param(real(0.0, strict=True), "Adam learning rate of decoder and encoder (authors: 1e-3)")
    gamma: float = param(probability(), "discount of the source return in L_pref (authors: 0.99)")
    beta_dcc: float = param(real(0.0), "beta_1, the weight of L_dcc (authors: 0.1)")
    beta_rec: float = param(real(0.0), "beta_2, the weight of L_rec (authors: 0.3)")
    dcc_form: str = param(one_of(*DCC_FORMS), "L_dcc through the true source simulator or a learned model")
    dcc_transitions: int = param(integer(1), "decoded transitions per step in L_dcc (subsampled from the batch)")
    checkpoint_every: int = param(integer(1), "steps between decoder checkpoints (the curve of Fig. 6)")
    hidden: int = param(integer(1), "units of the decoder's LSTM")
    dropout: float = param(rate(), "dropout on the LSTM's features while training")


@dataclass(frozen=True)
class MPCParams:
    """The cross-domain planner (Fig. 3, Alg. 2) and its refinements."""

    horizon: int = param(integer(1), "h, steps of each imagined trajectory (authors: 20)")
    samples: int = param(integer(1), "m, candidate sequences a step (authors: 50)")
    noise_std: float = param(real(0.0), "std of the Gaussian noise on the BC actions (authors: 0.01)")
    noise_on: str = param(one_of(*NOISE_ON), "noise on the first action only (authors) or on all")
    iterations: int = param(integer(1), "CEM / MPPI iterations a step")
    elites: int = param(integer(1), "CEM elites")
    init_std: float = param(real(0.0, strict=True), "CEM initial std, MPPI noise std (actions in [-1, 1])")
    temperature: float = param(real(0.0, strict=True), "MPPI temperature on the source-return scores")


@dataclass(frozen=True)
class EvaluationParams:
    """How methods are measured: true target return on fresh initial states."""

    episodes: int = param(integer(1), "evaluation episodes per method and seed (fresh initial states)")
    validation_episodes: int = param(integer(1), "episodes per decoder checkpoint (the curve; other seeds)")
    planners: list = param(names_from(PLANNERS), "planners compared with the final CDPC decoder")


@dataclass(frozen=True)
class BaselineParams:
    """The baselines that learn from D_tar alone (stage baselines@TASK-SEED; sac_off_tr@TASK-SEED
    reads sac_gradient_steps)."""

    bc_fractions: list = param(shares(), "X of BC-top-X%: shares of D_tar's episodes, best first by the "
                                         "preference-fitted ranking")
    bc_iterations: int = param(integer(1), "minibatch steps of each BC-top-X% policy")
    sac_gradient_steps: int = param(integer(1), "gradient steps of SAC-Off-TR and SAC-Off-RM (experts.sac settings)")
    reward_model_iterations: int = param(integer(1), "steps of SAC-Off-RM's Bradley-Terry reward model")
    reward_model_batch_pairs: int = param(integer(1), "labelled pairs per reward-model step")


@dataclass(frozen=True)
class DCCParams:
    """DCC (stage dcc@TASK-SEED): correspondences by dynamics cycle consistency; no reward, no preferences."""

    source_model_iterations: int = param(integer(1), "steps of the source forward model F_src, trained first")
    rounds: int = param(integer(1), "rounds, each a state-map phase then an action-map phase (authors: 3)")
    steps_per_round: int = param(integer(1), "steps of each phase (authors: 7000)")
    batch_size: int = param(integer(1), "transitions a step (authors: 32)")
    lr: float = param(real(0.0, strict=True), "Adam learning rate of the maps and the discriminator (authors: 1e-4)")
    adversarial_weight: float = param(real(0.0), "weight of the LSGAN term (authors: 10)")
    dynamics_weight: float = param(real(0.0), "weight of the dynamics cycle L1 (authors: 100)")
    action_cycle_weight: float = param(real(0.0), "weight of the action cycle L1 (authors: 30)")
    checkpoint_every: int = param(integer(1), "steps between checkpoints of the maps (the curve of Fig. 6)")
    hidden: list = param(positive_ints(), "hidden widths of the state map G (authors: 64, 256)")
    action_hidden: list = param(positive_ints(), "hidden widths of each action map P and H")
    discriminator_hidden: list = param(positive_ints(), "hidden widths of the discriminator")


@dataclass(frozen=True)
class DCCCheckParams:
    """DCC and CMD without CII (stage dcc_check): Reacher as its own target, coordinates permuted."""

    seed: int = param(random_seed(), "seed of the data, the permutations and the training")
    transitions: int = param(integer(1), "steps of each of the two Reacher datasets (source, permuted target)")
    expert_ratio: float = param(probability(), "share of pi_src episodes in each dataset")
    source_model_iterations: int = param(integer(1), "steps of F_src")
    dcc_steps_per_round: int = param(integer(1), "steps of each DCC phase (the dcc section's weights, its rounds)")
    cmd_steps: int = param(integer(1), "CMD steps (the cmd section's weights)")
    repair_steps: int = param(integer(2), "DCC steps from the swapped start (one round)")
    eval_episodes: int = param(integer(1), "episodes of the mapped policy and the expert")


@dataclass(frozen=True)
class CMDParams:
    """CMD (stage cmd@TASK-SEED), built from its description: DCC's terms, a transition discriminator, joint steps."""

    source_model_iterations: int = param(integer(1), "steps of the source forward model F_src, trained first")
    steps: int = param(integer(1), "joint steps of the three maps")
    batch_size: int = param(integer(1), "transitions a step")
    lr: float = param(real(0.0, strict=True), "Adam learning rate of the maps and the discriminator")
    adversarial_weight: float = param(real(0.0), "weight of the LSGAN term on transitions")
    dynamics_weight: float = param(real(0.0), "weight of the dynamics cycle L1")
    action_cycle_weight: float = param(real(0.0), "weight of the action cycle L1")
    checkpoint_every: int = param(integer(1), "steps between checkpoints of the maps (the curve of Fig. 6)")
    hidden: list = param(positive_ints(), "hidden widths of the state map G (DCC's)")
    action_hidden: list = param(positive_ints(), "hidden widths of each action map P and H (DCC's)")
    discriminator_hidden: list = param(positive_ints(), "hidden widths of the transition discriminator")


@dataclass(frozen=True)
class CATParams:
    """CAT-TR (stage cat_tr@TASK-SEED): PPO in the target with the true reward, through pi_src."""

    timesteps: int = param(integer(1), "target-interaction budget of PPO (rounded up to whole rollouts; "
                                       "CAT's code: 2e6)")
    n_steps: int = param(integer(2), "PPO rollout length (CAT: 2048; SB3's PPO needs > 1)")
    n_epochs: int = param(integer(1), "PPO epochs a rollout (CAT: 10)")
    batch_size: int = param(integer(2), "PPO minibatch (SB3's 64; SB3's PPO needs > 1), at most n_steps")
    learning_rate: float = param(real(0.0, strict=True), "PPO learning rate (CAT: 3e-4)")
    clip_range: float = param(real(0.0, strict=True), "PPO clip range (CAT: 0.2)")
    checkpoint_every: int = param(integer(1), "timesteps between checkpoints of G (Fig. 6); a multiple of n_steps")
    gamma: float = param(probability(), "PPO discount (SB3's 0.99)")
    gae_lambda: float = param(probability(), "PPO's GAE lambda (SB3's 0.95)")
    encoder_hidden: list = param(positive_ints(), "hidden widths (tanh) of the state encoder G and the action "
                                                  "encoder H")
    value_hidden: list = param(positive_ints(), "hidden widths (tanh) of the value network")
    normalizer_steps: int = param(integer(0), "random-action target steps for G's input statistics, counted in "
                                              "the interactions (0: no normaliser)")
    log_std_init: float = param(finite(), "initial log-std of the Gaussian policy")


@dataclass(frozen=True)
class NaiveParams:
    """The naive method of App. B (stage naive_cdpc@TASK-SEED): the action encoder by preference consistency."""

    iterations: int = param(integer(1), "Adam steps of the action encoder")
    batch_pairs: int = param(integer(1), "labelled source pairs per step (as the decoder's 32)")
    lr: float = param(real(0.0, strict=True), "Adam learning rate (as the decoder's 1e-3)")
    checkpoint_every: int = param(integer(1), "steps between checkpoints (the curve of Fig. 12)")
    source_pairs: int = param(integer(1), "distinct pairs of source episodes labelled by their source returns")
    hidden: list = param(positive_ints(), "hidden widths of the action encoder psi")
    equal_threshold: float = param(real(0.0), "source return gap at or below which a source pair is labelled equal")


# The keys each planner reads (cdpc.mpc.make_planner; tests/test_sweeps.py checks it): a
# sweep of a key no method of it reads would draw flat lines and choose nothing.
PLANNER_KEYS = {
    "random_shooting": ("horizon", "samples", "noise_std", "noise_on"),
    "cem": ("horizon", "samples", "iterations", "elites", "init_std"),
    "mppi": ("horizon", "samples", "iterations", "init_std", "temperature"),
}
# A sweep reruns the planner only (stage sweep_<name>): it can vary the planner's numeric keys.
SWEEP_KEYS = tuple(f"mpc.{f.name}" for f in dataclasses.fields(MPCParams)
                   if set(f.metadata["rule"].types) <= {int, float})


@dataclass(frozen=True)
class SweepParams:
    """One sweep: one planner key set to each of its values in turn, measured on validation episodes."""

    key: str = param(one_of(*SWEEP_KEYS), "the dotted params key it varies, the rest of mpc as params.yaml has it")
    values: list = param(numbers(), "the values it tries, each allowed by the key's own rule; each is one "
                                    "condition, one stage item")
    methods: list = param(names_from(PLANNERS), "the planners run at each value, each one that reads the key")
    tasks: list = param(names_from(PAIR_NAMES), "tasks it runs on, of study.tasks (it plans with their models)")
    seeds: list = param(random_seeds(), "learning seeds whose models and CDPC decoder it plans with, of study.seeds")
    episodes: int = param(integer(1), "validation episodes per seed and value (never the evaluation's)")


@dataclass(frozen=True)
class ModelNoiseParams:
    """App. F.1 / Table 3: CDPC planning through a noisy dynamics model (stage model_noise@TASK-SEED-ALPHA)."""

    alphas: list = param(noise_scales(), "alpha: the noise std on every imagined state, as a share of each target "
                                         "dimension's range in D_tar; each value is one stage item")
    planner: str = param(one_of(*PLANNERS), "the planner CDPC runs with (its settings: mpc)")
    tasks: list = param(names_from(PAIR_NAMES), "tasks it runs on, of study.tasks (it plans with their models)")
    seeds: list = param(random_seeds(), "learning seeds whose models and CDPC decoder it plans with, of study.seeds")


# A data sweep recollects D_tar (and its labels) with one of these keys changed, then retrains
# on it: |D_tar| (Fig. 5), the expert share alpha (Fig. 9), the flipped labels beta (Fig. 10),
# the number of labelled pairs.
DATA_SWEEP_KEYS = ("data.transitions", "data.expert_ratio", "preferences.flip_ratio", "preferences.n_pairs")
# The method stages a data sweep may run at each value, besides D_tar's, the models' and the
# CDPC decoder's (CAT-TR learns online, without D_tar: its runs of the main study stand for every value)
DATA_SWEEP_METHODS = ("evaluate", "baselines", "sac_off_tr", "dcc", "cmd")


@dataclass(frozen=True)
class DataSweepParams:
    """One data sweep: D_tar recollected with one key set to each of its values, every method retrained on it."""

    key: str = param(one_of(*DATA_SWEEP_KEYS), "the dotted params key it varies; params.yaml's own value is the "
                                                "main study's runs, so the values leave it out")
    values: list = param(numbers(), "the values it tries, each allowed by the key's own rule; each is one "
                                    "condition: its own D_tar, models and decoder")
    methods: list = param(names_from(DATA_SWEEP_METHODS), "the method stages run at each value (evaluate: CDPC and "
                                                          "its references, which every sweep needs), each with its "
                                                          "block in dvc.yaml")
    tasks: list = param(names_from(PAIR_NAMES), "tasks it runs on, of study.tasks (it reuses their experts and "
                                                "source data)")
    seeds: list = param(random_seeds(), "learning seeds at each value, of study.seeds (paired with the main study's)")


def section_summary(section) -> str:
    """The first line of a section's description: a dataclass's docstring, a NamedEntries' doc."""
    return (section.doc if isinstance(section, NamedEntries) else section.__doc__).splitlines()[0]


@dataclass(frozen=True)
class NamedEntries:
    """A section of entries under names the user chooses, each validated by `entry` (params `sweeps`).

    Adding an entry is data: a name (it becomes part of stage names and paths, so lowercase
    letters, digits and _), and its keys.
    """

    entry: type
    doc: str


SWEEPS = NamedEntries(SweepParams, "Sweeps on validation episodes (stages sweep_<name>@TASK-SEED-VALUE, "
                                   "sweep_figures@<name>): each a planner key and its values")
DATA_SWEEPS = NamedEntries(DataSweepParams, "Sweeps of D_tar (stages <name>_<stage>@<name>-VALUE-TASK[-SEED], "
                                            "data_sweep_figure@<name>): each a data key and its values")
_ENTRY_NAME = re.compile(r"[a-z][a-z0-9_]*")


@dataclass(frozen=True)
class Params:
    gridworld: GridworldParams
    study: StudyParams
    experts: ExpertParams
    data: DataParams
    preferences: PreferenceParams
    target_models: TargetModelParams
    decoder: DecoderParams
    mpc: MPCParams
    evaluation: EvaluationParams
    baselines: BaselineParams
    dcc: DCCParams
    cmd: CMDParams
    dcc_check: DCCCheckParams
    cat_tr: CATParams
    naive_cdpc: NaiveParams
    model_noise: ModelNoiseParams
    sweeps: dict  # name -> SweepParams
    data_sweeps: dict  # name -> DataSweepParams


SECTIONS: dict[str, type | NamedEntries] = {
    "gridworld": GridworldParams,
    "study": StudyParams,
    "experts": ExpertParams,
    "data": DataParams,
    "preferences": PreferenceParams,
    "target_models": TargetModelParams,
    "decoder": DecoderParams,
    "mpc": MPCParams,
    "evaluation": EvaluationParams,
    "baselines": BaselineParams,
    "dcc": DCCParams,
    "cmd": CMDParams,
    "dcc_check": DCCCheckParams,
    "cat_tr": CATParams,
    "naive_cdpc": NaiveParams,
    "model_noise": ModelNoiseParams,
    "sweeps": SWEEPS,
    "data_sweeps": DATA_SWEEPS,
}


# ----------------------------------------------------------------------- parsing


def _suggest(name: str, known: list[str]) -> str:
    close = difflib.get_close_matches(name, known, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _type_ok(value: Any, types: tuple[type, ...]) -> bool:
    # YAML's `true` is a bool, and bool is an int in Python: never accept it as a number.
    if isinstance(value, bool):
        return bool in types
    return isinstance(value, types)


def _reject_unknown(given, allowed: list[str], where: str, kind: str, source: str) -> None:
    """One error line for the first name in `given` that is not in `allowed`."""
    for name in given:
        if name not in allowed:
            raise ParamsError(
                f"{source}: unknown {kind} {where}{name}{_suggest(str(name), allowed)}; "
                f"allowed {kind}s: {', '.join(allowed)}"
            )


def _check_rule(rule: Rule, value: Any, where: str, source: str) -> Any:
    if not _type_ok(value, rule.types) or not rule.check(value):
        # A string where a list belongs passes YAML, then breaks DVC's templating of every
        # stage ("'Value' object is not iterable"): say how the list is written.
        hint = f"; a YAML list is written [{value}]" if list in rule.types and isinstance(value, str) else ""
        raise ParamsError(f"{source}: {where} = {value!r} is not allowed: expected {rule.expected}{hint}")
    return value


def _parse_value(f: dataclasses.Field, value: Any, where: str, source: str) -> Any:
    if "section" in f.metadata:
        return _parse_section(f.metadata["section"], value, where, source)
    if "mapping" in f.metadata:
        return _parse_mapping(f.metadata["mapping"], value, where, source)
    return _check_rule(f.metadata["rule"], value, where, source)


def _parse_section(cls: type, raw: Any, where: str, source: str, partial: bool = False) -> Any:
    if not isinstance(raw, dict):
        raise ParamsError(f"{source}: {where} must be a mapping of keys, got {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _reject_unknown(raw, list(fields), f"{where}.", "key", source)
    values = {}
    for name, f in fields.items():
        if name not in raw:
            if partial:
                continue
            raise ParamsError(f"{source}: missing key {where}.{name} ({f.metadata['doc']})")
        values[name] = _parse_value(f, raw[name], f"{where}.{name}", source)
    return SimpleNamespace(**values) if partial else cls(**values)


def _parse_named(spec: NamedEntries, raw: Any, where: str, source: str) -> dict:
    if not isinstance(raw, dict) or not raw:
        raise ParamsError(f"{source}: {where} must be a non-empty mapping of names to entries, got {raw!r}")
    for name in raw:
        if not isinstance(name, str) or not _ENTRY_NAME.fullmatch(name):
            raise ParamsError(f"{source}: {where} has the name {name!r}, which is not allowed: expected lowercase "
                              "letters, digits and _, starting with a letter (it names stages and folders)")
    return {name: _parse_section(spec.entry, value, f"{where}.{name}", source) for name, value in raw.items()}


def _parse_any(cls: type | NamedEntries, raw: Any, where: str, source: str, partial: bool = False) -> Any:
    if isinstance(cls, NamedEntries):
        return _parse_named(cls, raw, where, source)
    return _parse_section(cls, raw, where, source, partial=partial)


def _parse_mapping(spec: tuple[tuple[str, ...], type | Rule], raw: Any, where: str, source: str) -> dict:
    keys, value_spec = spec
    if not isinstance(raw, dict) or not raw:
        raise ParamsError(f"{source}: {where} must be a non-empty mapping, got {raw!r}")
    _reject_unknown(raw, list(keys), f"{where}.", "name", source)
    if isinstance(value_spec, Rule):
        return {key: _check_rule(value_spec, value, f"{where}.{key}", source) for key, value in raw.items()}
    return {key: _parse_section(value_spec, value, f"{where}.{key}", source) for key, value in raw.items()}


def _check_consistency(params: Params, source: str) -> None:
    """Across sections: every task's source and target env has an expert to train."""
    for task in params.study.tasks:
        for role, env_id in zip(ROLES, PAIR_ENV_IDS[task]):
            key, listed = env_key(env_id), getattr(params.experts, f"{role}_steps")
            if key not in listed:
                raise ParamsError(
                    f"{source}: study.tasks includes {task!r}, whose {role} env {key} has no entry in "
                    f"experts.{role}_steps (add `{key}: <SAC steps>`)"
                )
    if params.decoder.dcc_form == "simulator":
        no_simulator = [task for task in params.study.tasks if task in ROBOSUITE_PAIR_NAMES]
        if no_simulator:
            raise ParamsError(
                f"{source}: decoder.dcc_form = 'simulator' is not allowed with study.tasks {no_simulator}: a "
                "robosuite source cannot be set to a decoded observation; use dcc_form: model")
    _check_planner(params.mpc, source)
    for name, check in SECTION_CHECKS.items():
        check(getattr(params, name), source)
    _check_pair_counts(params, source)
    _check_sweeps(params, source)


def _check_cat(cat: CATParams, source: str) -> None:
    """Across CAT's keys: checkpoints fall between rollouts, and a minibatch is part of one."""
    if cat.checkpoint_every % cat.n_steps:
        raise ParamsError(f"{source}: cat_tr.checkpoint_every = {cat.checkpoint_every} is not allowed: expected "
                          f"a multiple of cat_tr.n_steps = {cat.n_steps} (checkpoints fall between rollouts)")
    if cat.batch_size > cat.n_steps:
        raise ParamsError(f"{source}: cat_tr.batch_size = {cat.batch_size} is not allowed: expected at most "
                          f"cat_tr.n_steps = {cat.n_steps}")


# Checks across the keys of one section: `parse` runs them, and `validate_section` on a whole section.
SECTION_CHECKS: dict[str, Callable[[Any, str], None]] = {"cat_tr": _check_cat}


def _check_planner(mpc: MPCParams, source: str) -> None:
    """Across the planner's keys (params mpc, or one condition of a sweep)."""
    if mpc.elites > mpc.samples:
        raise ParamsError(f"{source}: mpc.elites = {mpc.elites} is not allowed: expected at most "
                          f"mpc.samples = {mpc.samples}")


def _pairs(m: int) -> int:
    return m * (m - 1) // 2


def _check_pair_counts(params: Params, source: str) -> None:
    """Pairs that no dataset of the configured size can hold (cdpc.data.make_preferences, naive_cdpc).

    A dataset of T transitions has at most T episodes, and the trajectories on each side of
    the held-out split grow with the episode count: what fails at T episodes fails for any
    dataset. The exact count is known only after collection; the library checks it then.
    """
    p, n = params.preferences, params.data.transitions
    held = round(p.heldout_fraction * n)  # as make_preferences splits
    if held < 2:
        raise ParamsError(f"{source}: preferences.heldout_fraction = {p.heldout_fraction} is not allowed: of at most "
                          f"data.transitions = {n} episodes it reserves {held}; held-out pairs need at least 2")
    for key, count, m in (("n_heldout_pairs", p.n_heldout_pairs, held), ("n_pairs", p.n_pairs, n - held)):
        if count > _pairs(m):
            raise ParamsError(f"{source}: preferences.{key} = {count} is not allowed: expected at most {_pairs(m)}, "
                              f"the distinct pairs of the at most {m} trajectories on its side of the split "
                              f"(data.transitions = {n}, heldout_fraction = {p.heldout_fraction})")
    most = _pairs(params.data.source_transitions)
    if params.naive_cdpc.source_pairs > most:
        raise ParamsError(f"{source}: naive_cdpc.source_pairs = {params.naive_cdpc.source_pairs} is not allowed: expected at "
                          f"most {most}, the distinct pairs of at most data.source_transitions = "
                          f"{params.data.source_transitions} source episodes")


def sweeps(params: Params) -> dict[str, SweepParams]:
    """Every sweep of params `sweeps`, by name."""
    return dict(params.sweeps)


def value_of(params: Params, key: str) -> Any:
    """The value of a dotted params key, e.g. value_of(params, "mpc.noise_std")."""
    section, name = key.split(".")
    return getattr(getattr(params, section), name)


def _rule(cls: type, name: str) -> Rule:
    return next(f.metadata["rule"] for f in dataclasses.fields(cls) if f.name == name)


def sweep_condition(planner: MPCParams, key: str, value: Any, methods: list, where: str = "sweep",
                    source: str = "notebook parameters") -> MPCParams:
    """The planner settings of one sweep condition: params `mpc` with `key` set to `value`, checked.

    The key must be one SweepParams allows, the value one that key's own rule allows, every
    method a planner that reads the key, and the planner's settings consistent with it.
    """
    _check_rule(_rule(SweepParams, "key"), key, f"{where}.key", source)
    _check_rule(_rule(SweepParams, "methods"), methods, f"{where}.methods", source)
    section, name = key.split(".")
    rule = _rule(SECTIONS[section], name)
    if not _type_ok(value, rule.types) or not _is_number(value) or not rule.check(value):
        raise ParamsError(f"{source}: {where}.values has {value!r}, which {key} does not allow: "
                          f"expected {rule.expected}")
    for method in methods:
        if name not in PLANNER_KEYS[method]:
            raise ParamsError(f"{source}: {where}.methods = {methods!r} is not allowed: {method} does not read "
                              f"{key} (it reads {', '.join(f'mpc.{k}' for k in PLANNER_KEYS[method])})")
    condition = dataclasses.replace(planner, **{name: value})
    _check_planner(condition, f"{source}: {where} at {key} = {value!r}")
    return condition


def _check_trained(section, where: str, params: Params, source: str) -> None:
    """A section that plans with the study's models names only tasks and seeds the study trains."""
    for axis in ("tasks", "seeds"):
        given, trained = getattr(section, axis), getattr(params.study, axis)
        outside = [x for x in given if x not in trained]
        if outside:
            raise ParamsError(f"{source}: {where}.{axis} = {given!r} is not allowed: {outside} not in "
                              f"study.{axis} = {trained!r} (it plans with the models the study trains)")


def _check_sweeps(params: Params, source: str) -> None:
    """Each sweep, and the model-noise runs: tasks and seeds the study trains; a sweep's conditions
    `sweep_condition` accepts."""
    _check_trained(params.model_noise, "model_noise", params, source)
    for name, sweep in sweeps(params).items():
        where = f"sweeps.{name}"
        _check_trained(sweep, where, params, source)
        for value in sweep.values:
            sweep_condition(params.mpc, sweep.key, value, sweep.methods, where, source)
    for name, sweep in params.data_sweeps.items():
        where = f"data_sweeps.{name}"
        _check_trained(sweep, where, params, source)
        if "evaluate" not in sweep.methods:
            raise ParamsError(f"{source}: {where}.methods = {sweep.methods!r} is not allowed: it needs evaluate "
                              "(CDPC and the references every data sweep's figure draws)")
        for value in sweep.values:
            _condition(params, name, value, source)


def _condition(params: Params, name: str, value: Any, source: str) -> Params:
    """Params at one value of data sweep `name`: its key set, the study cut to its tasks and seeds."""
    sweep, where = params.data_sweeps[name], f"data_sweeps.{name}"
    section, key = sweep.key.split(".")
    rule = _rule(SECTIONS[section], key)
    if not _type_ok(value, rule.types) or not rule.check(value):
        raise ParamsError(f"{source}: {where}.values has {value!r}, which {sweep.key} does not allow: "
                          f"expected {rule.expected}")
    if value == value_of(params, sweep.key):
        raise ParamsError(f"{source}: {where}.values has {value!r}, params.yaml's own {sweep.key}: the main "
                          "study's runs are that condition (its figure reads them); leave it out")
    study = dataclasses.replace(params.study, tasks={t: params.study.tasks[t] for t in sweep.tasks},
                                seeds=list(sweep.seeds))
    condition = dataclasses.replace(params, study=study,
                                    **{section: dataclasses.replace(getattr(params, section), **{key: value})})
    _check_pair_counts(condition, f"{source}: {where} at {sweep.key} = {value!r}")
    return condition


def data_condition(params: Params, condition: str) -> Params:
    """Params under a data condition "SWEEP/VALUE" (the runner's --condition): see `_condition`."""
    from cdpc.study import condition_name

    name, _, text = condition.partition("/")
    if name not in params.data_sweeps:
        raise ParamsError(f"condition {condition!r}: no data sweep {name!r}; data_sweeps: "
                          f"{', '.join(params.data_sweeps) or '(none)'}")
    values = params.data_sweeps[name].values
    value = next((v for v in values if condition_name(v) == text), None)
    if value is None:
        raise ParamsError(f"condition {condition!r}: data_sweeps.{name}.values = {values!r} has no {text!r}")
    return _condition(params, name, value, "params.yaml")


def _check_top_level(raw: Any, source: str) -> dict:
    """The file's top level: a mapping of sections (DVC reads an empty file as no params at all)."""
    if raw is None:
        raise ParamsError(f"{source}: the file holds no parameters (empty, or comments only); expected a mapping "
                          f"of sections: {', '.join(SECTIONS)}")
    if not isinstance(raw, dict):
        shown = repr(raw) if len(repr(raw)) <= 60 else repr(raw)[:57] + "..."
        raise ParamsError(f"{source}: the top level must be a mapping of sections ({', '.join(SECTIONS)}), "
                          f"got a {type(raw).__name__}: {shown}")
    return raw


def parse(raw: Any, source: str = "params.yaml") -> Params:
    """Validate a params mapping (as read from YAML) into typed, frozen sections."""
    _check_top_level(raw, source)
    _reject_unknown(raw, list(SECTIONS), "", "section", source)
    parsed = {}
    for name, cls in SECTIONS.items():
        if name not in raw:
            raise ParamsError(f"{source}: missing section {name!r} ({section_summary(cls)})")
        parsed[name] = _parse_any(cls, raw[name], name, source)
    params = Params(**parsed)
    _check_consistency(params, source)
    return params


# Mappings a profile replaces whole instead of merging: they choose a set of envs.
REPLACED_BY_PROFILES = ("tasks", "source_steps", "target_steps")


def merge(base: dict, override: dict) -> dict:
    """Deep-merge `override` into a copy of `base`.

    Mappings merge key by key, except those named in REPLACED_BY_PROFILES (a profile lists
    the envs it wants, and only those); everything else is replaced.
    """
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key not in REPLACED_BY_PROFILES:
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.safe_load, except that a key given twice in one mapping is an error.

    safe_load silently keeps the last value; DVC's reader refuses the file ("YAML file
    structure is corrupted"), so both must see the same params.
    """

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *base` may be overridden key by key
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:  # unhashable: the base constructor reports it
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _yaml_error(path: Path, text: str, err: yaml.YAMLError) -> ParamsError:
    """One line: file:line:column, the problem (and where its context started), no traceback."""
    if isinstance(err, yaml.MarkedYAMLError):
        mark, problem = err.problem_mark or err.context_mark, err.problem or err.context or str(err)
        line, column = (mark.line + 1, mark.column + 1) if mark else (None, None)
        if err.context and err.problem and err.context_mark:
            problem += f" ({err.context} at {err.context_mark.line + 1}:{err.context_mark.column + 1})"
    elif isinstance(err, yaml.reader.ReaderError):  # a character YAML refuses; its position counts characters
        line = text.count("\n", 0, err.position) + 1
        column = err.position - (text.rfind("\n", 0, err.position) + 1) + 1
        problem = f"unacceptable character #x{err.character:04x}" if isinstance(err.character, int) else err.reason
    else:
        line, column, problem = None, None, str(err)
    where = f"{path}:{line}:{column}" if line is not None else str(path)
    return ParamsError(f"{where}: not valid YAML: {problem}")


def read_yaml(path: str | Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise ParamsError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ParamsError(f"{path}: cannot be read as UTF-8 text: {err}") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        raise _yaml_error(path, text, err) from None


def profile_names(root: str | Path) -> list[str]:
    return sorted(p.stem for p in (Path(root) / PROFILES_DIR).glob("*.yaml"))


def profile_overrides(root: str | Path, profile: str) -> dict:
    names = profile_names(root)
    if profile not in names:
        raise ParamsError(f"unknown profile {profile!r}; known profiles: default, {', '.join(names)}")
    overrides = read_yaml(Path(root) / PROFILES_DIR / f"{profile}.yaml") or {}
    if not isinstance(overrides, dict):
        raise ParamsError(f"{PROFILES_DIR}/{profile}.yaml: expected a mapping of sections")
    return overrides


def load_raw(path: str | Path = "params.yaml", profile: str | None = None) -> dict:
    """params.yaml as a plain dict, with a profile's overrides merged in if one is named."""
    path = Path(path)
    raw = _check_top_level(read_yaml(path), str(path))  # a profile merges into a mapping only
    if profile not in (None, "default"):
        raw = merge(raw, profile_overrides(path.parent, profile))
    return raw


def load(path: str | Path = "params.yaml", profile: str | None = None) -> Params:
    source = str(path) if profile in (None, "default") else f"{path} + profile {profile}"
    params = parse(load_raw(path, profile), source)
    pipeline = Path(path).parent / "dvc.yaml"
    if pipeline.is_file():
        check_sweep_stages(params, read_yaml(pipeline), source)
    return params


def check_sweep_stages(params: Params, pipeline: Any, source: str) -> None:
    """Every sweep has its block in dvc.yaml (DVC's matrix cannot take a sweep's axes from its
    name): a sweep without one would run nothing; a misspelled name is named here."""
    stages = pipeline.get("stages", {}) if isinstance(pipeline, dict) else {}
    declared = [name[len("sweep_"):] for name in stages if name.startswith("sweep_") and name != "sweep_figures"]
    for name in params.sweeps:
        if name not in declared:
            raise ParamsError(f"{source}: sweeps.{name} has no stage sweep_{name} in dvc.yaml{_suggest(name, declared)}; "
                              "a sweep needs its block there (docs/extending.md)")
    for name, sweep in params.data_sweeps.items():
        wanted = data_sweep_stages(name, sweep)
        missing = [block for block in wanted if block not in stages]
        if missing:
            raise ParamsError(f"{source}: data_sweeps.{name} has no stage {missing[0]} in dvc.yaml; a data sweep "
                              f"needs one block per stage ({', '.join(wanted)}: docs/extending.md)")
        # a block of a method the sweep does not list would still run: DVC reads blocks, not `methods`
        extra = [block for block in stages if block.startswith(f"{name}_") and block not in wanted
                 and block[len(name) + 1:] in DATA_SWEEP_METHODS]
        if extra:
            raise ParamsError(f"{source}: dvc.yaml has stage {extra[0]}, but data_sweeps.{name}.methods = "
                              f"{sweep.methods!r} does not list {extra[0][len(name) + 1:]}: add it, or remove the block")


def data_sweep_stages(name: str, sweep: DataSweepParams) -> list[str]:
    """The dvc.yaml blocks of data sweep `name`: D_tar, the models, the CDPC decoder, each of its methods."""
    return [f"{name}_{stage}" for stage in ("data_target", "models", "decoder", *sweep.methods)]


def section_dict(params: Params, section: str) -> dict:
    return dataclasses.asdict(getattr(params, section))


def validate_section(section: str, values: dict, partial: bool = False) -> Any:
    """Validate one section given as keyword values (the notebooks' parameters cell).

    Returns the section's dataclass, which is what the library takes. partial=True checks
    only the keys given and returns them as a namespace: for a notebook that receives part
    of a section.
    """
    source = "notebook parameters"
    cls = SECTIONS.get(section)
    if cls is None:
        raise ParamsError(f"unknown section {section!r}; allowed sections: {', '.join(SECTIONS)}")
    parsed = _parse_any(cls, values, section, source, partial=partial)
    if not partial and section in SECTION_CHECKS:
        SECTION_CHECKS[section](parsed, source)
    return parsed


def validate_parts(**sections: dict) -> SimpleNamespace:
    """Validate the parts of several sections a notebook receives, e.g. data={"max_episode_steps": 0}.

    Returns one namespace of the given keys per section (`validate_section(..., partial=True)`).
    """
    return SimpleNamespace(**{name: validate_section(name, values, partial=True) for name, values in sections.items()})


def validate_study(tasks: list[str], seeds: list[int]) -> StudyParams:
    """Check that the notebook's tasks and seeds are ones the study allows (as `study` would)."""
    return validate_section("study", {"tasks": task_envs(tasks), "seeds": seeds})


def validate_run(task: str, seed: int) -> StudyParams:
    """Check a notebook's one task and learning seed (as `study.tasks` and `study.seeds` would)."""
    return validate_study([task], [seed])


def _env_id(key: str, role: str, known: tuple[str, ...]) -> str:
    if key not in known:
        raise ParamsError(f"env = {key!r} is not a {role} env; {role} envs: {', '.join(known)}")
    return next(i for pair in PAIR_ENV_IDS.values() for i in pair if env_key(i) == key)


def source_env_id(key: str) -> str:
    """The gym id of a source env key (for the notebooks' env parameter), checked."""
    return _env_id(key, "source", SOURCE_ENVS)


def target_env_id(key: str) -> str:
    """The gym id of a target env key, checked."""
    return _env_id(key, "target", TARGET_ENVS)


def exit_code(command: Callable[[], Any], *errors: type[Exception]) -> int:
    """Run a command-line entry point: its exit code, 0 when it returns none; a ParamsError (or
    one of `errors`) is one line on stderr and exit code 2, never a traceback."""
    try:
        result = command()
    except (ParamsError, *errors) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return result if isinstance(result, int) else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cdpc.config", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="validate params.yaml (and a profile)")
    check.add_argument("path", nargs="?", default="params.yaml")
    check.add_argument("--profile", default=None)
    args = parser.parse_args(argv)

    def check_params() -> None:
        load(args.path, args.profile)
        print(f"{args.path}: ok" + (f" (profile {args.profile})" if args.profile else ""))

    return exit_code(check_params)


if __name__ == "__main__":
    sys.exit(main())
