"""The scripted preference teacher: labels pairs of target trajectories by their hidden returns.

The paper's learner gets preferences tau_i > tau_j over target trajectories instead of
rewards. Here a scripted teacher produces them from the true returns (read through
`cdpc.data.firewall.true_returns`, the privileged accessor); the labels themselves carry
only trajectory indices and outcomes, so everything downstream stays reward-free.

How labels are made (`make_preferences`), each step with its own random stream of `seed`,
so that e.g. changing the flip ratio flips labels of the very same pairs:

1. **Split.** A share `heldout_fraction` of the trajectories is reserved for held-out pairs
   (the preference-accuracy metric, App. C.3); training and held-out pairs never share a
   trajectory.
2. **Pairs.** `n_pairs` distinct unordered pairs among the training trajectories (and
   `n_heldout_pairs` among the held-out ones), each shown in a random order.
3. **Teacher.** |R_first - R_second| <= equal_threshold gives y = 0.5 ("equal"). Otherwise
   "deterministic": y = 1 if the first has the higher return, else 0; "bradley_terry":
   y = 1 with probability sigmoid((R_first - R_second) / temperature).
4. **Flips** (Fig. 10). Exactly round(flip_ratio * n) of the n strict (non-equal) TRAINING
   labels, chosen at random, are flipped (y -> 1 - y). Equal labels are left alone (a flipped
   "equal" is still "equal"), and held-out labels are never flipped: they measure how well
   a decoder agrees with the teacher, not with the noise injected into training.

y: 1 = first preferred, 0 = second preferred, 0.5 = equal.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from cdpc.config import TEACHERS, PreferenceParams  # noqa: F401  (TEACHERS: cdpc.data's)
from cdpc.io import atomic_path, write_json

LABELS_FORMAT = "cdpc-preferences/1"


@dataclass(frozen=True, eq=False)
class PreferenceLabels:
    """Labelled pairs: first [K], second [K] (trajectory indices), label [K] in {0, 0.5, 1},
    heldout [K] (bool: pair belongs to the held-out split); n_trajectories; settings (params
    `preferences`, what made them)."""

    first: np.ndarray
    second: np.ndarray
    label: np.ndarray
    heldout: np.ndarray
    n_trajectories: int
    settings: PreferenceParams

    def __post_init__(self):
        _validate_arrays(self.first, self.second, self.label, self.heldout, self.n_trajectories, where="labels")
        for name in ("first", "second", "label", "heldout"):
            array = np.ascontiguousarray(getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    def __len__(self) -> int:
        return len(self.label)

    def train(self) -> "PreferenceLabels":
        """The training pairs only."""
        return self._subset(~self.heldout)

    def heldout_pairs(self) -> "PreferenceLabels":
        """The held-out pairs only (for preference accuracy, App. C.3)."""
        return self._subset(self.heldout)

    def _subset(self, mask: np.ndarray) -> "PreferenceLabels":
        return PreferenceLabels(self.first[mask], self.second[mask], self.label[mask], self.heldout[mask],
                                self.n_trajectories, self.settings)

    def content_hash(self) -> str:
        digest = hashlib.sha256()
        for array in (self.first.astype(np.int64), self.second.astype(np.int64),
                      self.label.astype(np.float64), self.heldout.astype(bool)):
            digest.update(array.tobytes())
        digest.update(str(self.n_trajectories).encode())
        return digest.hexdigest()

    # ------------------------------------------------------------ files

    def save(self, path: str | os.PathLike) -> Path:
        """Write `path` (.npz, arrays + JSON header) atomically, and a readable `path`.json beside it."""
        path = Path(path)
        header = {"format": LABELS_FORMAT, "n_trajectories": int(self.n_trajectories),
                  "settings": asdict(self.settings), "n_pairs": len(self), "n_heldout": int(self.heldout.sum()),
                  "sha256": self.content_hash()}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as handle:
                np.savez(handle, first=self.first.astype(np.int64), second=self.second.astype(np.int64),
                         label=self.label.astype(np.float64), heldout=self.heldout.astype(bool),
                         header=np.array(json.dumps(header, sort_keys=True)))
        write_json(path.with_name(path.name + ".json"), header)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, expected_settings: PreferenceParams | None = None) -> "PreferenceLabels":
        """Read labels written by `save`; ValueError naming the file if anything is off."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as archive:
                arrays = {k: archive[k] for k in ("first", "second", "label", "heldout", "header")}
            header = json.loads(str(arrays["header"]))
            settings = PreferenceParams(**header["settings"])  # a record of what made them: the keys must match
            labels = cls(arrays["first"], arrays["second"], arrays["label"], arrays["heldout"],
                         int(header["n_trajectories"]), settings)
        except FileNotFoundError:
            raise
        except Exception as error:
            raise ValueError(f"{path} is not a valid preference-label file: {type(error).__name__}: {error}") from None
        if header.get("format") != LABELS_FORMAT or header.get("sha256") != labels.content_hash():
            raise ValueError(f"{path} is corrupt: its content does not match its header")
        if expected_settings is not None and settings != expected_settings:
            differing = [f.name for f in fields(PreferenceParams)
                         if getattr(settings, f.name) != getattr(expected_settings, f.name)]
            raise ValueError(f"{path} was made with other settings; differing: {', '.join(differing)}")
        return labels


def _validate_arrays(first, second, label, heldout, n_trajectories, *, where: str) -> None:
    k = len(label)
    for name, array in (("first", first), ("second", second), ("label", label), ("heldout", heldout)):
        if np.ndim(array) != 1 or len(array) != k:
            raise ValueError(f"{where}: {name} must have shape ({k},), got {np.shape(array)}")
    if not np.isin(label, (0.0, 0.5, 1.0)).all():
        raise ValueError(f"{where}: labels must be 0, 0.5 or 1")
    for name, array in (("first", first), ("second", second)):
        if k and (np.min(array) < 0 or np.max(array) >= n_trajectories):
            raise ValueError(f"{where}: {name} indices must be in [0, {n_trajectories})")
    if np.any(np.asarray(first) == np.asarray(second)):
        raise ValueError(f"{where}: a pair compares a trajectory with itself")


# ---------------------------------------------------------------- the teacher


def make_preferences(returns: np.ndarray, settings: PreferenceParams) -> PreferenceLabels:
    """Label pairs of trajectories by their true `returns` [E]; see the module docstring.

    settings: params `preferences`. Labels without held-out pairs take n_heldout_pairs 0 and
    heldout_fraction 0 (which params.yaml does not allow: its held-out pairs measure accuracy).
    """
    returns = np.asarray(returns, dtype=np.float64)
    if returns.ndim != 1 or len(returns) < 2 or not np.isfinite(returns).all():
        raise ValueError(f"returns must be a 1-d array of >= 2 finite numbers, got shape {returns.shape}")
    n = len(returns)
    n_heldout_traj = int(round(settings.heldout_fraction * n))
    if settings.heldout_fraction > 0 and n_heldout_traj < 2:
        raise ValueError(f"heldout_fraction={settings.heldout_fraction} of {n} trajectories reserves "
                         f"{n_heldout_traj}; held-out pairs need at least 2")
    split_rng, pair_rng, heldout_pair_rng, teacher_rng, flip_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(settings.seed).spawn(5))

    order = split_rng.permutation(n)
    heldout_pool, train_pool = np.sort(order[:n_heldout_traj]), np.sort(order[n_heldout_traj:])
    train_first, train_second = _sample_pairs(train_pool, settings.n_pairs, pair_rng, what="n_pairs")
    held_first, held_second = _sample_pairs(heldout_pool, settings.n_heldout_pairs, heldout_pair_rng,
                                            what="n_heldout_pairs")
    first = np.concatenate([train_first, held_first])
    second = np.concatenate([train_second, held_second])
    heldout = np.concatenate([np.zeros(len(train_first), bool), np.ones(len(held_first), bool)])

    label = _teacher_labels(returns[first] - returns[second], settings, teacher_rng)
    label = _flip(label, ~heldout, settings.flip_ratio, flip_rng)
    return PreferenceLabels(first, second, label, heldout, n, settings)


def _sample_pairs(pool: np.ndarray, count: int, rng: np.random.Generator, *, what: str):
    """`count` distinct unordered pairs of `pool`, each in a random order."""
    m = len(pool)
    possible = m * (m - 1) // 2
    if count > possible:
        raise ValueError(f"{what}={count} is more than the {possible} distinct pairs of {m} trajectories")
    if count == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    codes = rng.choice(possible, size=count, replace=False)
    i, j = _decode_pair_codes(codes, m)
    swap = rng.random(count) < 0.5
    a, b = np.where(swap, j, i), np.where(swap, i, j)
    return pool[a].astype(np.int64), pool[b].astype(np.int64)


def _decode_pair_codes(codes: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Map codes 0 .. m(m-1)/2 - 1 to pairs i < j (row-major over the upper triangle).

    Row i starts at code  start(i) = i*m - i*(i+1)/2. Solve for i with floating point,
    then correct by one in either direction to be exact.
    """
    codes = np.asarray(codes, dtype=np.int64)

    def start(i):
        return i * m - i * (i + 1) // 2

    i = np.floor(((2 * m - 1) - np.sqrt((2 * m - 1) ** 2 - 8 * codes.astype(np.float64))) / 2).astype(np.int64)
    i = np.clip(i, 0, m - 2)
    i = np.where(start(i) > codes, i - 1, i)
    i = np.where(start(i + 1) <= codes, i + 1, i)
    j = codes - start(i) + i + 1
    return i, j


def _teacher_labels(differences: np.ndarray, settings: PreferenceParams, rng: np.random.Generator) -> np.ndarray:
    """y for return differences R_first - R_second."""
    if settings.teacher == "deterministic":
        label = (differences > 0).astype(np.float64)
    else:
        p_first = 0.5 * (1.0 + np.tanh(differences / (2.0 * settings.temperature)))  # sigmoid, no overflow
        label = (rng.random(len(differences)) < p_first).astype(np.float64)
    label[np.abs(differences) <= settings.equal_threshold] = 0.5
    return label


def _flip(label: np.ndarray, eligible: np.ndarray, ratio: float, rng: np.random.Generator) -> np.ndarray:
    """Flip exactly round(ratio * n) of the n eligible strict labels."""
    candidates = np.flatnonzero(eligible & (label != 0.5))
    n_flip = int(round(ratio * len(candidates)))
    chosen = rng.choice(candidates, size=n_flip, replace=False)
    label = label.copy()
    label[chosen] = 1.0 - label[chosen]
    return label
