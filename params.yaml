# The default profile: sized for a 2-core laptop CPU. Other profiles (profiles/*.yaml)
# override parts of it; see README "Profiles". Validated by cdpc/config.py.

gridworld:            # the CII toy of Fig. 1 / App. A (stage: gridworld)
  seed: 0
  trajectories: self_avoiding   # self_avoiding: all 12 start-to-goal paths; random: random walks
  n_random_trajectories: 40
  random_horizon: 8
  n_inits: 50         # random initialisations of each learned decoder
  steps: 2000
  lr: 0.05
  init_scale: 1.0
  dcc_weight: 10.0
  marginal_weight: 10.0
  entropy_start: 30.0
  anneal_fraction: 0.7

study:                # the MuJoCo / robosuite stages
  tasks:              # task: its source and target env, as cdpc.envs.pairs names them (checked)
    reacher-3joints: {source: Reacher-obsreward-v0, target: Reacher-3joints-v0}
  seeds: [0, 1, 2, 3, 4]  # learning seeds of the CDPC stages (experts and data have their own)

experts:              # SAC experts: pi_src for sources, the D_tar expert for targets
  seed: 0
  eval_every: 5000
  eval_episodes: 10
  checkpoint_every: 5000
  sac:                # App. C.2: batch 128, lr 3e-4 for Q, policy and alpha; 256x256 networks
    batch_size: 128
    learning_rate: 0.0003
    net_arch: [256, 256]
    buffer_size: 100000        # >= expert_steps here; the paper profile uses 1e6
    learning_starts: 1000
    gamma: 0.99
    tau: 0.005
    train_freq: 1
    gradient_steps: 1
  source_steps:       # SAC steps per source env (key: gym id without "cdpc/"); stage expert_source@ENV
    Reacher-obsreward-v0: 30000
  target_steps:       # per target env; stage expert_target@ENV (the whole Reacher family)
    Reacher-3joints-v0: 40000
    Reacher-4joints-v0: 40000
    Reacher-5joints-v0: 40000
    Reacher-6joints-v0: 40000

data:                 # datasets (stages data_target@ENV, data_source@ENV)
  seed: 0
  transitions: 50000          # |D_tar| (paper: 5e5)
  expert_ratio: 0.2           # alpha: share of target-expert trajectories (Fig. 9 varies it)
  source_transitions: 20000   # source-domain rollouts, rewards kept (the source is fully accessible)
  source_expert_ratio: 0.5
  max_episode_steps: 0        # data and evaluation; 0: each env's own (Reacher 50, HalfCheetah 1000)

preferences:          # the scripted teacher over pairs of D_tar trajectories
  seed: 0
  n_pairs: 2000
  n_heldout_pairs: 500
  heldout_fraction: 0.2
  teacher: deterministic      # or bradley_terry
  temperature: 1.0
  flip_ratio: 0.0             # beta of Fig. 10
  equal_threshold: 0.0

target_models:        # learned models of the planner (stage models@TASK-SEED); no rewards
  dynamics_members: 5
  dynamics_hidden: 200        # laptop scale; the authors' 5 x 250 (10,000 steps) is the paper profile's
  dynamics_layers: 3
  dynamics_iterations: 5000
  bc_iterations: 5000
  bc_top_fraction: 0.2        # BC clones the best 20% of D_tar by the preference-fitted ranking
  batch_size: 128

decoder:              # the state decoder, L_pref + beta_dcc L_dcc + beta_rec L_rec (Eq. 5)
  iterations: 500
  batch_pairs: 32
  lr: 0.001
  gamma: 0.99
  beta_dcc: 0.1
  beta_rec: 0.3
  dcc_form: simulator         # or model: a learned source dynamics model (differentiable)
  dcc_transitions: 3200       # = 64 trajectories x 50 steps on Reacher: every decoded transition
  checkpoint_every: 50
  hidden: 128                 # LSTM units
  dropout: 0.1                # on the LSTM's features, in training

mpc:                  # the cross-domain planner (Fig. 3)
  horizon: 20
  samples: 50
  noise_std: 0.05             # chosen on validation episodes (sweeps below; README "Choices")
  noise_on: all
  iterations: 3               # CEM / MPPI
  elites: 5
  init_std: 0.05              # CEM / MPPI sampling std, chosen like noise_std: wider search exploits the model
  temperature: 1.0

baselines:            # learned from D_tar alone (stage baselines@TASK-SEED); SAC uses experts.sac
  bc_fractions: [0.1, 0.2, 0.5]
  bc_iterations: 5000
  sac_gradient_steps: 10000
  reward_model_iterations: 2000
  reward_model_batch_pairs: 32

dcc:                  # DCC (stage dcc@TASK-SEED): unsupervised correspondences; the authors' settings
  source_model_iterations: 5000
  rounds: 3
  steps_per_round: 7000
  batch_size: 32
  lr: 0.0001
  adversarial_weight: 10.0
  dynamics_weight: 100.0
  action_cycle_weight: 30.0
  checkpoint_every: 3500
  hidden: [64, 256]           # the state map G
  action_hidden: [64, 256]    # each action map, P and H
  discriminator_hidden: [64, 64]

cmd:                  # CMD (stage cmd@TASK-SEED), from its description; DCC's settings, as many steps
  source_model_iterations: 5000
  steps: 42000
  batch_size: 32
  lr: 0.0001
  adversarial_weight: 10.0
  dynamics_weight: 100.0
  action_cycle_weight: 30.0
  checkpoint_every: 3500
  hidden: [64, 256]
  action_hidden: [64, 256]
  discriminator_hidden: [64, 64]

dcc_check:            # stage dcc_check: DCC and CMD where there is no CII (Reacher, coordinates permuted)
  seed: 0
  transitions: 20000
  expert_ratio: 0.2
  source_model_iterations: 3000
  dcc_steps_per_round: 2000
  cmd_steps: 12000
  repair_steps: 4000
  eval_episodes: 10

cat_tr:                  # CAT-TR (stage cat_tr@TASK-SEED): PPO with the TRUE target reward through pi_src
  timesteps: 204800   # target interactions (CAT's code: 2e6; the paper profile's)
  n_steps: 2048
  n_epochs: 10
  batch_size: 64
  learning_rate: 0.0003
  clip_range: 0.2
  checkpoint_every: 20480
  gamma: 0.99         # SB3's PPO defaults
  gae_lambda: 0.95
  encoder_hidden: [64, 64]    # G and H (tanh)
  value_hidden: [64, 64]
  normalizer_steps: 1000      # random-action target steps for G's input statistics, counted in the budget
  log_std_init: 0.0

naive_cdpc:                # App. B / Fig. 12 (stage naive_cdpc@TASK-SEED): pi_src through CDPC's decoder and an action
  iterations: 1000    # encoder trained by preference consistency against the SAC-Off-RM reward model
  batch_pairs: 32
  lr: 0.001
  checkpoint_every: 100
  source_pairs: 5000
  hidden: [64, 64]    # the action encoder psi
  equal_threshold: 0.0

evaluation:           # true target return on fresh initial states (never the data's)
  episodes: 50                # fresh initial states, the same for every method and seed
  validation_episodes: 5
  planners: [random_shooting, cem, mppi]

model_noise:          # App. F.1 / Table 3 (stages model_noise@TASK-SEED-ALPHA): CDPC planning through a dynamics
                      # model whose every imagined state gets Gaussian noise of std alpha x that dimension's D_tar range
  alphas: [0.0, 0.01, 0.05, 0.1, 0.2]
  planner: random_shooting
  tasks: [reacher-3joints]
  seeds: [0, 1, 2, 3, 4]

sweeps:               # one planner key varied on VALIDATION episodes (stages sweep_<name>@TASK-SEED-VALUE,
                      # sweep_figures@<name>); the rest of the planner is mpc's. Each value is one stage item.
  planner_noise:      # random shooting's noise on the BC actions (mpc.noise_on's); 0: every candidate is BC's rollout
    key: mpc.noise_std
    values: [0.0, 0.01, 0.05, 0.1, 0.3]
    methods: [random_shooting]
    tasks: [reacher-3joints]
    seeds: [0, 1, 2]
    episodes: 10
  planner_init_std:   # CEM's initial std and MPPI's noise std
    key: mpc.init_std
    values: [0.02, 0.05, 0.1, 0.3]
    methods: [cem, mppi]
    tasks: [reacher-3joints]
    seeds: [0, 1, 2]
    episodes: 10

data_sweeps:          # D_tar recollected with one key changed, every stage of `methods` rerun on it (stages
                      # <name>_<stage>@<name>-VALUE-TASK[-SEED[-cdpc]], data_sweep_figure@<name>). params.yaml's own
                      # value is the main study's runs (same seeds, same evaluation episodes): the values leave it out.
  target_size:        # Fig. 5: |D_tar| (the expert share, labels and training budgets as above)
    key: data.transitions
    values: [10000, 25000, 200000]
    methods: [evaluate, baselines, sac_off_tr, dcc, cmd]
    tasks: [reacher-3joints]
    seeds: [0, 1, 2]
  expert_share:       # Fig. 9: alpha, the share of target-expert trajectories in D_tar
    key: data.expert_ratio
    values: [0.0, 0.1, 0.5]
    methods: [evaluate]
    tasks: [reacher-3joints]
    seeds: [0, 1, 2]
  label_flips:        # Fig. 10: beta, the share of flipped preference labels
    key: preferences.flip_ratio
    values: [0.1, 0.2, 0.5]
    methods: [evaluate]
    tasks: [reacher-3joints]
    seeds: [0, 1, 2]
