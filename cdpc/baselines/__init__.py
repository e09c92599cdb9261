"""The paper's baselines, compared with CDPC under the same evaluation protocol.

  DCC          Zhang et al. 2021: state decoder and action encoder from unpaired data by
               dynamics cycle consistency (frozen source model) + adversarial terms   (not yet)
  CMD          Gui et al. 2023: unsupervised cross-morphology adaptation              (not yet)
  CAT-TR       You et al. 2022: PPO in the target with the true reward, guided by
               pi_src through learned correspondences (privileged)                    (not yet)
  SAC-Off-TR   offline SAC on D_tar with the true target reward (privileged):
               `train_offline_sac` on `true_reward_transitions`                       (here)
  SAC-Off-RM   offline SAC on D_tar with a reward model fitted to the preferences:
               `train_reward_model`, `predicted_rewards`, then `train_offline_sac`    (here)
  BC-top-X%    behaviour cloning of the preference-ranked best X% of D_tar:
               `cdpc.models.train_bc` on `cdpc.data.top_fraction`                     (exists)
  naive CDPC   App. B: decoder and action encoder both by preference consistency,
               pi_src acting through them (Fig. 12)                                   (not yet)

Offline SAC here is plain SAC on a fixed buffer, with no conservatism (see offline_sac).
"""

from cdpc.baselines.offline_sac import train_offline_sac
from cdpc.baselines.reward_model import RewardModel, predicted_rewards, train_reward_model
from cdpc.baselines.sac_off_tr import true_reward_transitions

__all__ = ["RewardModel", "predicted_rewards", "train_offline_sac", "train_reward_model",
           "true_reward_transitions"]
