"""The paper's baselines, compared with CDPC under the same evaluation protocol (`cdpc.protocol`).

  DCC          Zhang et al. 2021: state map and action maps from unpaired data by dynamics
               cycle consistency through a frozen source model, plus adversarial terms;
               pi_src acts through the maps. No target reward, no preferences   `dcc`
  CMD          Gui et al. 2023, built from its description (no public code): transition-level
               adversarial alignment + dynamics cycle consistency, maps trained jointly  `cmd`
               (what DCC and CMD share: `correspondence`; the no-CII check: `permuted`)
  CAT-TR       You et al. 2022: PPO in the target with the TRUE reward, through pi_src and
               learned state and action encoders (privileged: reward and interaction)  `cat_tr`
  SAC-Off-TR   offline SAC on D_tar with the TRUE target reward (privileged):
               `train_offline_sac` on the rewards read by `sac_off_tr`        `offline_sac`, `sac_off_tr`
  SAC-Off-RM   offline SAC on D_tar with a reward model fitted to the preferences:
               `train_reward_model`, `predicted_rewards`, then `train_offline_sac`  `reward_model`
  BC-top-X%    behaviour cloning of the preference-ranked best X% of D_tar:
               `cdpc.models.train_bc` on `cdpc.data.top_fraction`                `bc_top`
  naive CDPC   App. B / Fig. 12: CDPC's decoder, and an action encoder trained by preference
               consistency against the SAC-Off-RM reward model; pi_src acts through both  `naive_cdpc`

Offline SAC here is plain SAC on a fixed buffer, with no conservatism (see offline_sac).
Each module is imported by its stage's notebook; only the reward-free offline pieces are
re-exported here. SAC-Off-TR's reader of the true rewards (`sac_off_tr`) is not:
its stage alone imports it, and the firewall scan (tests/test_data.py) allows no other.
"""

from cdpc.baselines.offline_sac import train_offline_sac
from cdpc.baselines.reward_model import RewardModel, predicted_rewards, train_reward_model

__all__ = ["RewardModel", "predicted_rewards", "train_offline_sac", "train_reward_model"]
