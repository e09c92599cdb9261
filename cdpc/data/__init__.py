"""Datasets of the study: collection, Minari storage, the reward firewall, preference labels.

Modules, in the order data flows:
  collect      episodes from an expert/uniform-random mixture, one initial state each
  store        atomic Minari datasets in project folders, metadata checked on load
  arrays       the flat, read-only episode layout shared by the dataset views
  padded       every episode as one padded tensor (what the LSTM decoder reads)
  firewall     the learners' reward-free view of target data; the ONE true-reward accessor
  source       source-domain datasets, rewards included
  preferences  the scripted teacher on hidden returns; labels saved and loaded
  ranking      trajectory rankings fitted to labels alone (best X%)
"""

from cdpc.data.arrays import EpisodeArrays, EpisodeSteps, Transitions
from cdpc.data.collect import Episode, collect_episodes, collection_params, expert_share
from cdpc.data.padded import PaddedEpisodes
from cdpc.data.firewall import TargetDataset, load_learner_dataset, read_behaviour, read_true_rewards, true_returns
from cdpc.data.preferences import TEACHERS, PreferenceLabels, make_preferences
from cdpc.data.ranking import fit_bradley_terry, top_fraction, win_rate_scores
from cdpc.data.source import SourceDataset, load_source_dataset
from cdpc.data.store import (
    DatasetCorruptError,
    DatasetError,
    DatasetMismatchError,
    check_metadata,
    collect_dataset,
    read_record,
    write_dataset,
)

__all__ = [
    "EpisodeArrays", "EpisodeSteps", "Transitions",
    "Episode", "collect_episodes", "collection_params", "expert_share",
    "PaddedEpisodes",
    "TargetDataset", "load_learner_dataset", "read_behaviour", "read_true_rewards", "true_returns",
    "TEACHERS", "PreferenceLabels", "make_preferences",
    "fit_bradley_terry", "top_fraction", "win_rate_scores",
    "SourceDataset", "load_source_dataset",
    "DatasetCorruptError", "DatasetError", "DatasetMismatchError", "check_metadata", "collect_dataset", "read_record", "write_dataset",
]
