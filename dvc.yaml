# The study's pipeline. Each stage runs `python -m cdpc.stage NAME [ITEM]`, which validates
# params.yaml, then executes the stage's notebook (the notebooks/*.py among its deps) with
# `papermill -k cdpc`.
# Every output is `persist`: DVC never deletes it before the command starts, and the stage
# runner (cdpc/stage.py) backs it up, validates the params, and puts it back unless the run succeeds.
# The reward firewall: of the stages that read D_tar, only data_target (the teacher) and
# sac_off_tr (SAC-Off-TR) read its stored rewards; the learners write the same bytes with those
# rewards zeroed (tests/test_firewall_stages.py: models, decoder, baselines, dcc, cmd, naive_cdpc).
# A stage's `meta` is read by the runners, never by DVC: default_minutes (stage.check_inputs) and,
# for cdpc.distributed, cpus (the cores a stage takes: default 1; all: a whole machine's, for the evaluation
# stages, whose lockstep batches run on every core as under dvc repro, cdpc.threads) and gpu (true: it uses a
# GPU where the engine has one).
stages:
  gridworld:
    cmd: python -m cdpc.stage gridworld
    meta: {default_minutes: 1.5}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/gridworld.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/gridworld.py
      - cdpc/gridworld_explorer.py
      - cdpc/io.py
      - cdpc/methods.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
    params:
      - gridworld
    outs:
      - data/notebooks/gridworld.ipynb:
          persist: true
      - figures/gridworld:
          cache: false
          persist: true
    metrics:
      - metrics/gridworld.json:
          cache: false
          persist: true
      - metrics/gridworld_runs.csv:
          cache: false
          persist: true
      - metrics/gridworld_training.csv:
          cache: false
          persist: true

  expert_source:      # SAC expert per source env: pi_src
    foreach: ${experts.source_steps}
    do:
      cmd: python -m cdpc.stage expert_source ${key}
      meta: {default_minutes: 13, gpu: true}   # rough wall time, default profile (stage.check_inputs); SAC uses a GPU where there is one (cdpc.distributed)
      deps:
        - notebooks/expert.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
      params:
        - experts.seed
        - experts.eval_every
        - experts.eval_episodes
        - experts.checkpoint_every
        - experts.sac
        - experts.source_steps.${key}
      outs:
        - data/experts/${key}:       # checkpoints live in .cdpc/experts/ENV/<settings digest>/ (notebooks/expert.py)
            persist: true
        - data/notebooks/expert_source/${key}.ipynb:
            persist: true
      metrics:
        - metrics/experts/${key}.json:
            cache: false
            persist: true
      plots:
        - metrics/experts/${key}_curve.csv:
            cache: false
            x: step
            y: return_mean
            title: "${key}: SAC expert learning curve"
            x_label: environment steps
            y_label: evaluation return (deterministic)
            persist: true

  expert_target:      # SAC expert per target env: the D_tar expert, the performance reference
    foreach: ${experts.target_steps}
    do:
      cmd: python -m cdpc.stage expert_target ${key}
      meta: {default_minutes: 15, gpu: true}   # rough wall time, default profile (stage.check_inputs); SAC uses a GPU where there is one (cdpc.distributed)
      deps:
        - notebooks/expert.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
      params:
        - experts.seed
        - experts.eval_every
        - experts.eval_episodes
        - experts.checkpoint_every
        - experts.sac
        - experts.target_steps.${key}
      outs:
        - data/experts/${key}:       # checkpoints live in .cdpc/experts/ENV/<settings digest>/ (notebooks/expert.py)
            persist: true
        - data/notebooks/expert_target/${key}.ipynb:
            persist: true
      metrics:
        - metrics/experts/${key}.json:
            cache: false
            persist: true
      plots:
        - metrics/experts/${key}_curve.csv:
            cache: false
            x: step
            y: return_mean
            title: "${key}: SAC expert learning curve"
            x_label: environment steps
            y_label: evaluation return (deterministic)
            persist: true

  data_target:        # D_tar and its preference labels, per target env
    foreach: ${experts.target_steps}
    do:
      cmd: python -m cdpc.stage data_target ${key}
      meta: {default_minutes: 1.5}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - notebooks/target_data.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/experts/${key}/expert.zip
      params:
        - data.seed
        - data.transitions
        - data.expert_ratio
        - data.max_episode_steps
        - preferences
      outs:
        - data/target/${key}:
            persist: true
        - data/notebooks/data_target/${key}.ipynb:
            persist: true
      metrics:
        - metrics/data/${key}.json:
            cache: false
            persist: true

  data_source:        # source-domain rollouts with rewards, per source env
    foreach: ${experts.source_steps}
    do:
      cmd: python -m cdpc.stage data_source ${key}
      meta: {default_minutes: 1}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - notebooks/source_data.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/experts/${key}/expert.zip
      params:
        - data.seed
        - data.source_transitions
        - data.source_expert_ratio
        - data.max_episode_steps
      outs:
        - data/source/${key}:
            persist: true
        - data/notebooks/data_source/${key}.ipynb:
            persist: true
      metrics:
        - metrics/data/${key}.json:
            cache: false
            persist: true

  task_inputs:        # each task's own copy of its two experts and datasets: its stages' only inputs
    foreach: ${study.tasks}
    do:
      cmd: python -m cdpc.study inputs ${key}
      meta: {default_minutes: 0.1}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/io.py
        - cdpc/paths.py
        - cdpc/study.py
        - data/experts/${item.source}/expert.zip
        - data/experts/${item.target}/expert.zip
        - data/target/${item.target}
        - data/source/${item.source}
      outs:
        - data/tasks/${key}:
            persist: true

  # ---- CDPC: per task and learning seed. Each stage reads its task's inputs from
  # data/tasks/TASK (stage task_inputs), so it depends on its own task's files only.
  models:             # target dynamics, BC policy, learned source dynamics
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage models ${item.task}/${item.seed}
    meta: {default_minutes: 2.5}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/target_models.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/io.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
    params:
      - target_models
      - decoder.dcc_form
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/models:
          persist: true
      - data/notebooks/models/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/models.json:
          cache: false
          persist: true

  decoder:            # the state decoder by Eq. 5 (cdpc), and without L_pref (no_pref, Fig. 7)
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
      variant: [cdpc, no_pref]
    cmd: python -m cdpc.stage decoder ${item.task}/${item.seed}/${item.variant}
    meta: {default_minutes: 1.2}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/decoder.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/decoder_training.py
      - cdpc/envs
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/resume.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
      - data/cdpc/${item.task}/seed${item.seed}/models
    params:
      - decoder
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/decoder_${item.variant}:   # persist: resumes
          persist: true
      - data/notebooks/decoder/${item.task}/${item.seed}/${item.variant}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/decoder_${item.variant}.json:
          cache: false
          persist: true

  evaluate:           # true target returns of CDPC and the references; the decoder curve
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage evaluate ${item.task}/${item.seed}
    meta: {default_minutes: 2.2, cpus: all}   # rough wall time, default profile (stage.check_inputs); cpus: the header
    deps:
      - notebooks/evaluate.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/decoder_training.py
      - cdpc/envs
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/imagination.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/mpc.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/protocol.py
      - cdpc/results.py
      - cdpc/resume.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
      - data/cdpc/${item.task}/seed${item.seed}/models
      - data/cdpc/${item.task}/seed${item.seed}/decoder_cdpc
      - data/cdpc/${item.task}/seed${item.seed}/decoder_no_pref
    params:
      - decoder.gamma
      - data.max_episode_steps
      - mpc
      - evaluation
    outs:
      - data/notebooks/evaluate/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/evaluate.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/evaluate_returns.csv:
          cache: false
          persist: true
    plots:
      - metrics/cdpc/${item.task}/seed${item.seed}/evaluate_curve.csv:
          cache: false
          x: iteration
          y: return_mean
          title: "${item.task} seed ${item.seed}: decoder performance"
          x_label: decoder training iterations
          y_label: average validation return
          persist: true

  baselines:          # BC-top-X%, SAC-Off-RM: target policies learned from D_tar and the preferences, no reward
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage baselines ${item.task}/${item.seed}
    meta: {default_minutes: 2.5}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/baselines.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/bc_top.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/reward_model.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/results.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
    params:
      - baselines
      - experts.sac
      - evaluation.episodes
      - data.max_episode_steps
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/baselines:
          persist: true
      - data/notebooks/baselines/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/baselines.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/baselines_returns.csv:
          cache: false
          persist: true

  sac_off_tr:         # SAC-Off-TR: offline SAC on D_tar with its true rewards (privileged, on the firewall's list)
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage sac_off_tr ${item.task}/${item.seed}
    meta: {default_minutes: 1.5}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/sac_off_tr.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/reward_model.py
      - cdpc/baselines/sac_off_tr.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/paths.py
      - cdpc/results.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
    params:
      - baselines.sac_gradient_steps
      - experts.sac
      - evaluation.episodes
      - data.max_episode_steps
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/sac_off_tr:
          persist: true
      - data/notebooks/sac_off_tr/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/sac_off_tr.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/sac_off_tr_returns.csv:
          cache: false
          persist: true

  dcc:                # DCC: unsupervised correspondences (no reward, no preferences); pi_src through them
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage dcc ${item.task}/${item.seed}
    meta: {default_minutes: 4.5}   # rough wall time, default profile (stage.check_inputs)
    deps: &correspondence_deps
      - notebooks/correspondence.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/cmd.py
      - cdpc/baselines/correspondence.py
      - cdpc/baselines/dcc.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/reward_model.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/imagination.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/mpc.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/protocol.py
      - cdpc/results.py
      - cdpc/resume.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
      - data/cdpc/${item.task}/seed${item.seed}/models
    params:
      - dcc
      - mpc
      - evaluation
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/dcc:   # persist: resumes
          persist: true
      - data/notebooks/dcc/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/dcc.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/dcc_returns.csv:
          cache: false
          persist: true
    plots:
      - metrics/cdpc/${item.task}/seed${item.seed}/dcc_curve.csv:
          cache: false
          x: iteration
          y: return_mean
          title: "${item.task} seed ${item.seed}: planner with DCC's state map"
          x_label: DCC training steps
          y_label: average validation return
          persist: true

  cmd:                # CMD (from its description): unsupervised correspondences; pi_src through them
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage cmd ${item.task}/${item.seed}
    meta: {default_minutes: 5.5}   # rough wall time, default profile (stage.check_inputs)
    deps: *correspondence_deps
    params:
      - cmd
      - mpc
      - evaluation
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/cmd:   # persist: resumes
          persist: true
      - data/notebooks/cmd/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/cmd.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/cmd_returns.csv:
          cache: false
          persist: true
    plots:
      - metrics/cdpc/${item.task}/seed${item.seed}/cmd_curve.csv:
          cache: false
          x: iteration
          y: return_mean
          title: "${item.task} seed ${item.seed}: planner with CMD's state map"
          x_label: CMD training steps
          y_label: average validation return
          persist: true

  dcc_check:          # DCC and CMD where there is no CII: Reacher as its own target, coordinates permuted
    cmd: python -m cdpc.stage dcc_check
    meta: {default_minutes: 3.5}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/dcc_check.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/cmd.py
      - cdpc/baselines/correspondence.py
      - cdpc/baselines/dcc.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/permuted.py
      - cdpc/baselines/reward_model.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/experts.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/resume.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/experts/Reacher-obsreward-v0
    params:
      - dcc_check
      - dcc
      - cmd
    outs:
      - data/dcc_check:   # persist: resumes
          persist: true
      - data/notebooks/dcc_check.ipynb:
          persist: true
      - figures/dcc_check:
          cache: false
          persist: true
    metrics:
      - metrics/dcc_check.json:
          cache: false
          persist: true

  cat_tr:             # CAT-TR: PPO in the target with the true reward through pi_src (privileged)
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage cat_tr ${item.task}/${item.seed}
    meta: {default_minutes: 4.4}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/cat_tr.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/cat_tr.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/reward_model.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/imagination.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/mpc.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/protocol.py
      - cdpc/results.py
      - cdpc/resume.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
      - data/cdpc/${item.task}/seed${item.seed}/models
    params:
      - cat_tr
      - mpc
      - evaluation
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/cat_tr:   # persist: resumes
          persist: true
      - data/notebooks/cat_tr/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/cat_tr.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/cat_tr_returns.csv:
          cache: false
          persist: true
    plots:
      - metrics/cdpc/${item.task}/seed${item.seed}/cat_tr_curve.csv:
          cache: false
          x: iteration
          y: return_mean
          title: "${item.task} seed ${item.seed}: planner with CAT's state encoder"
          x_label: PPO timesteps
          y_label: average validation return
          persist: true

  naive_cdpc:         # App. B / Fig. 12: pi_src through CDPC's decoder and a preference-trained action encoder
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage naive_cdpc ${item.task}/${item.seed}
    meta: {default_minutes: 2}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/naive_cdpc.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/naive_cdpc.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/reward_model.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/methods.py
      - cdpc/models
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/results.py
      - cdpc/resume.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}     # its experts and datasets, and no other task's
      - data/cdpc/${item.task}/seed${item.seed}/decoder_cdpc
      - data/cdpc/${item.task}/seed${item.seed}/baselines
    params:
      - naive_cdpc
      - evaluation
      - data.max_episode_steps
    outs:
      - data/cdpc/${item.task}/seed${item.seed}/naive_cdpc:   # persist: resumes
          persist: true
      - data/notebooks/naive_cdpc/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/cdpc/${item.task}/seed${item.seed}/naive_cdpc.json:
          cache: false
          persist: true
      - metrics/cdpc/${item.task}/seed${item.seed}/naive_cdpc_returns.csv:
          cache: false
          persist: true
    plots:
      - metrics/cdpc/${item.task}/seed${item.seed}/naive_cdpc_curve.csv:
          cache: false
          x: iteration
          y: return_mean
          title: "${item.task} seed ${item.seed}: naive CDPC (Fig. 12)"
          x_label: action-encoder training iterations
          y_label: average validation return
          persist: true

  cdpc_figures:       # Fig. 6, 7, 8 and the planners, aggregated over seeds
    foreach: ${study.tasks}
    do:
      cmd: python -m cdpc.stage cdpc_figures ${key}
      meta: {default_minutes: 0.5}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - notebooks/cdpc_figures.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/results.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/statistics.py
        - cdpc/study.py
        - cdpc/threads.py
        - metrics/cdpc/${key}
      params:
        - study.seeds
      outs:
        - data/notebooks/cdpc_figures/${key}.ipynb:
            persist: true
        - figures/cdpc/${key}:
            cache: false
            persist: true
      metrics:
        - metrics/cdpc_summary/${key}.json:
            cache: false
            persist: true
        - metrics/cdpc_summary/${key}.csv:
            cache: false
            persist: true

  # ---- Sweeps (params `sweeps`): one planner key varied on VALIDATION episodes. A condition
  # (task, seed, value) is one stage item and one file, so conditions never overwrite each
  # other and each is cached; a value added reruns nothing else. DVC's matrix cannot take a
  # sweep's axes from its name, so each sweep has its block, the same but for the name
  # (tests/test_sweeps.py checks each sweep of params.yaml has one).
  sweep_planner_noise:
    matrix:
      task: ${sweeps.planner_noise.tasks}
      seed: ${sweeps.planner_noise.seeds}
      value: ${sweeps.planner_noise.values}
    cmd: python -m cdpc.stage sweep_planner planner_noise/${item.task}/${item.seed}/${item.value}
    meta: {default_minutes: 0.3, cpus: all}   # rough wall time, default profile (stage.check_inputs); cpus: the header
    deps: &sweep_deps
      - notebooks/sweep_planner.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/imagination.py
      - cdpc/io.py
      - cdpc/models
      - cdpc/mpc.py
      - cdpc/paths.py
      - cdpc/protocol.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}   # Protocol reads D_tar's episodes and labels
      - data/cdpc/${item.task}/seed${item.seed}/models
      - data/cdpc/${item.task}/seed${item.seed}/decoder_cdpc
    params:                  # not values, tasks, seeds: those name the items
      - sweeps.planner_noise.key
      - sweeps.planner_noise.methods
      - sweeps.planner_noise.episodes
      - mpc
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/notebooks/sweep_planner/planner_noise/${item.task}/${item.seed}/${item.value}.ipynb:
          persist: true
    metrics:
      - metrics/sweeps/planner_noise/${item.task}/seed${item.seed}/${item.value}.json:
          cache: false
          persist: true

  sweep_planner_init_std:
    matrix:
      task: ${sweeps.planner_init_std.tasks}
      seed: ${sweeps.planner_init_std.seeds}
      value: ${sweeps.planner_init_std.values}
    cmd: python -m cdpc.stage sweep_planner planner_init_std/${item.task}/${item.seed}/${item.value}
    meta: {default_minutes: 0.3, cpus: all}   # rough wall time, default profile (stage.check_inputs); cpus: the header
    deps: *sweep_deps
    params:
      - sweeps.planner_init_std.key
      - sweeps.planner_init_std.methods
      - sweeps.planner_init_std.episodes
      - mpc
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/notebooks/sweep_planner/planner_init_std/${item.task}/${item.seed}/${item.value}.ipynb:
          persist: true
    metrics:
      - metrics/sweeps/planner_init_std/${item.task}/seed${item.seed}/${item.value}.json:
          cache: false
          persist: true

  sweep_figures:      # each sweep over seeds: mean and t-interval per value, its choice, its figure
    foreach: ${sweeps}
    do:
      cmd: python -m cdpc.stage sweep_figures ${key}
      meta: {default_minutes: 0.2}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - notebooks/sweep_figures.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/stage.py
        - cdpc/study.py
        - metrics/sweeps/${key}
      params:
        - sweeps.${key}
        - ${item.key}          # the swept key's value in params.yaml, against the sweep's choice
      outs:
        - data/notebooks/sweep_figures/${key}.ipynb:
            persist: true
        - figures/sweeps/${key}.png:
            cache: false
            persist: true
        - figures/sweeps/${key}.pdf:
            cache: false
            persist: true
      metrics:
        - metrics/sweeps/${key}.json:
            cache: false
            persist: true
        - metrics/sweeps/${key}.csv:
            cache: false
            persist: true

  # ---- data sweeps (params data_sweeps; docs/extending.md): each value recollects D_tar, and
  # every stage of the sweep reruns on it. A block per stage and sweep, as DVC's matrix cannot
  # take a sweep's values from its name. Each body is a YAML merge key of the anchor
  # (&condition_<stage>) in the first block of that stage: expert_share's for D_tar, the models,
  # the decoder and evaluate; target_size's for the baselines, SAC-Off-TR, DCC and CMD. Removing
  # the block that holds an anchor breaks every block that merges it: move the anchor first.
  # Each block's deps: what its notebook reads, of the task's inputs and the condition's D_tar.
  expert_share_data_target:   # its D_tar and labels, the key set to the value (the task's copy of the target expert)
    matrix:
      sweep: [expert_share]
      value: ${data_sweeps.expert_share.values}
      task: ${data_sweeps.expert_share.tasks}
    <<: &condition_data_target
      meta: {default_minutes: 0.5}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage data_target ${item.task} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/target_data.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/tasks/${item.task}/target_expert.zip
      params:
        - data.seed
        - data.transitions
        - data.expert_ratio
        - data.max_episode_steps
        - preferences
        - data_sweeps.${item.sweep}.key
      outs:
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target:
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/data_target/${item.task}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/data/${item.task}.json:
            cache: false
            persist: true

  expert_share_models:   # as models@, on the condition's D_tar
    matrix:
      sweep: [expert_share]
      value: ${data_sweeps.expert_share.values}
      task: ${data_sweeps.expert_share.tasks}
      seed: ${data_sweeps.expert_share.seeds}
    <<: &condition_models
      meta: {default_minutes: 1.8}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage models ${item.task}/${item.seed} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/target_models.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/tasks/${item.task}/source
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
      params:
        - target_models
        - decoder.dcc_form
      outs:
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/models:
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/models/${item.task}/${item.seed}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/models.json:
            cache: false
            persist: true

  expert_share_decoder:   # the CDPC decoder (the ablation is the main study's)
    matrix:
      sweep: [expert_share]
      value: ${data_sweeps.expert_share.values}
      task: ${data_sweeps.expert_share.tasks}
      seed: ${data_sweeps.expert_share.seeds}
      variant: [cdpc]
    <<: &condition_decoder
      meta: {default_minutes: 2.3}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage decoder ${item.task}/${item.seed}/${item.variant} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/decoder.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/decoder_training.py
        - cdpc/envs
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/losses.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/resume.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/tasks/${item.task}/source_expert.zip
        - data/tasks/${item.task}/source
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/models
      params:
        - decoder
      outs:
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/decoder_${item.variant}:   # persist: resumes
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/decoder/${item.task}/${item.seed}/${item.variant}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/decoder_${item.variant}.json:
            cache: false
            persist: true

  expert_share_evaluate:   # CDPC, its untrained decoder and the references; its decoder curve
    matrix:
      sweep: [expert_share]
      value: ${data_sweeps.expert_share.values}
      task: ${data_sweeps.expert_share.tasks}
      seed: ${data_sweeps.expert_share.seeds}
    <<: &condition_evaluate
      meta: {default_minutes: 2.2, cpus: all}   # rough wall time, default profile (stage.check_inputs); cpus: the header
      cmd: python -m cdpc.stage evaluate ${item.task}/${item.seed} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/evaluate.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/decoder_training.py
        - cdpc/envs
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/imagination.py
        - cdpc/io.py
        - cdpc/losses.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/mpc.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/protocol.py
        - cdpc/results.py
        - cdpc/resume.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/tasks/${item.task}/target_expert.zip
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/models
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/decoder_cdpc
      params:
        - decoder.gamma
        - data.max_episode_steps
        - mpc
        - evaluation
      outs:
        - data/notebooks/conditions/${item.sweep}/${item.value}/evaluate/${item.task}/${item.seed}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/evaluate.json:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/evaluate_returns.csv:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/evaluate_curve.csv:
            cache: false
            persist: true

  label_flips_data_target:
    matrix:
      sweep: [label_flips]
      value: ${data_sweeps.label_flips.values}
      task: ${data_sweeps.label_flips.tasks}
    <<: *condition_data_target

  label_flips_models:
    matrix:
      sweep: [label_flips]
      value: ${data_sweeps.label_flips.values}
      task: ${data_sweeps.label_flips.tasks}
      seed: ${data_sweeps.label_flips.seeds}
    <<: *condition_models

  label_flips_decoder:
    matrix:
      sweep: [label_flips]
      value: ${data_sweeps.label_flips.values}
      task: ${data_sweeps.label_flips.tasks}
      seed: ${data_sweeps.label_flips.seeds}
      variant: [cdpc]
    <<: *condition_decoder

  label_flips_evaluate:
    matrix:
      sweep: [label_flips]
      value: ${data_sweeps.label_flips.values}
      task: ${data_sweeps.label_flips.tasks}
      seed: ${data_sweeps.label_flips.seeds}
    <<: *condition_evaluate

  target_size_data_target:
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
    <<: *condition_data_target

  target_size_models:
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
    <<: *condition_models

  target_size_decoder:
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
      variant: [cdpc]
    <<: *condition_decoder

  target_size_evaluate:
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
    <<: *condition_evaluate

  target_size_baselines:   # BC-top-X%, SAC-Off-RM
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
    <<: &condition_baselines
      meta: {default_minutes: 4.5}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage baselines ${item.task}/${item.seed} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/baselines.py
        - cdpc/__init__.py
        - cdpc/baselines/__init__.py
        - cdpc/baselines/bc_top.py
        - cdpc/baselines/offline_sac.py
        - cdpc/baselines/reward_model.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/losses.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/results.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
      params:
        - baselines
        - experts.sac
        - evaluation.episodes
        - data.max_episode_steps
      outs:
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/baselines:
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/baselines/${item.task}/${item.seed}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/baselines.json:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/baselines_returns.csv:
            cache: false
            persist: true

  target_size_sac_off_tr:   # SAC-Off-TR (privileged)
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
    <<: &condition_sac_off_tr
      meta: {default_minutes: 3.0}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage sac_off_tr ${item.task}/${item.seed} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/sac_off_tr.py
        - cdpc/__init__.py
        - cdpc/baselines/__init__.py
        - cdpc/baselines/offline_sac.py
        - cdpc/baselines/reward_model.py
        - cdpc/baselines/sac_off_tr.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/io.py
        - cdpc/losses.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/paths.py
        - cdpc/results.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
      params:
        - baselines.sac_gradient_steps
        - experts.sac
        - evaluation.episodes
        - data.max_episode_steps
      outs:
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/sac_off_tr:
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/sac_off_tr/${item.task}/${item.seed}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/sac_off_tr.json:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/sac_off_tr_returns.csv:
            cache: false
            persist: true

  target_size_dcc:   # DCC
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
    <<: &condition_dcc
      meta: {default_minutes: 8}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage dcc ${item.task}/${item.seed} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/correspondence.py
        - cdpc/__init__.py
        - cdpc/baselines/__init__.py
        - cdpc/baselines/cmd.py
        - cdpc/baselines/correspondence.py
        - cdpc/baselines/dcc.py
        - cdpc/baselines/offline_sac.py
        - cdpc/baselines/reward_model.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/imagination.py
        - cdpc/io.py
        - cdpc/losses.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/mpc.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/protocol.py
        - cdpc/results.py
        - cdpc/resume.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/tasks/${item.task}/source_expert.zip
        - data/tasks/${item.task}/source
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/models
      params:
        - dcc
        - mpc
        - evaluation
        - decoder.gamma
        - data.max_episode_steps
      outs:
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/dcc:   # persist: resumes
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/dcc/${item.task}/${item.seed}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/dcc.json:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/dcc_returns.csv:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/dcc_curve.csv:
            cache: false
            persist: true

  target_size_cmd:   # CMD
    matrix:
      sweep: [target_size]
      value: ${data_sweeps.target_size.values}
      task: ${data_sweeps.target_size.tasks}
      seed: ${data_sweeps.target_size.seeds}
    <<: &condition_cmd
      meta: {default_minutes: 12}   # rough wall time, default profile (stage.check_inputs)
      cmd: python -m cdpc.stage cmd ${item.task}/${item.seed} --condition ${item.sweep}/${item.value}
      deps:
        - notebooks/correspondence.py
        - cdpc/__init__.py
        - cdpc/baselines/__init__.py
        - cdpc/baselines/cmd.py
        - cdpc/baselines/correspondence.py
        - cdpc/baselines/dcc.py
        - cdpc/baselines/offline_sac.py
        - cdpc/baselines/reward_model.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/imagination.py
        - cdpc/io.py
        - cdpc/losses.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/mpc.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/protocol.py
        - cdpc/results.py
        - cdpc/resume.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - data/tasks/${item.task}/source_expert.zip
        - data/tasks/${item.task}/source
        - data/conditions/${item.sweep}/${item.value}/tasks/${item.task}/target
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/models
      params:
        - cmd
        - mpc
        - evaluation
        - decoder.gamma
        - data.max_episode_steps
      outs:
        - data/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/cmd:   # persist: resumes
            persist: true
        - data/notebooks/conditions/${item.sweep}/${item.value}/cmd/${item.task}/${item.seed}.ipynb:
            persist: true
      metrics:
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/cmd.json:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/cmd_returns.csv:
            cache: false
            persist: true
        - metrics/conditions/${item.sweep}/${item.value}/cdpc/${item.task}/seed${item.seed}/cmd_curve.csv:
            cache: false
            persist: true

  data_sweep_figure:  # Fig. 5, 9, 10: a data sweep over seeds, every method at each value, paired with CDPC
    matrix:
      sweep: ${data_sweeps}
    cmd: python -m cdpc.stage data_sweep_figure ${item.sweep}
    meta: {default_minutes: 0.3}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/data_sweep_figure.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/io.py
      - cdpc/methods.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/results.py
      - cdpc/stage.py
      - cdpc/statistics.py
      - cdpc/study.py
      - metrics/conditions/${item.sweep}
      - metrics/cdpc         # the main study's runs: params.yaml's own value, and CAT-TR (coarse: every task and seed)
    params:
      - data_sweeps            # (whole: a params key cannot name the item's sweep)
      - data.transitions       # the main study's value of each key a data sweep may vary
      - data.expert_ratio
      - preferences.flip_ratio
      - preferences.n_pairs
    outs:
      - data/notebooks/data_sweep_figure/${item.sweep}.ipynb:
          persist: true
      - figures/data_sweeps/${item.sweep}:
          cache: false
          persist: true
    metrics:
      - metrics/data_sweeps/${item.sweep}.json:
          cache: false
          persist: true
      - metrics/data_sweeps/${item.sweep}.csv:
          cache: false
          persist: true

  # ---- Table 3 (App. F.1, params `model_noise`): CDPC planning through a noisy dynamics model, on the
  # evaluation episodes. A condition (task, seed, alpha) is one stage item and one file.
  model_noise:
    matrix:
      task: ${model_noise.tasks}
      seed: ${model_noise.seeds}
      alpha: ${model_noise.alphas}
    cmd: python -m cdpc.stage model_noise ${item.task}/${item.seed}/${item.alpha}
    meta: {default_minutes: 0.5, cpus: all}   # rough wall time, default profile (stage.check_inputs); cpus: the header
    deps:
      - notebooks/model_noise.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/imagination.py
      - cdpc/io.py
      - cdpc/model_noise.py
      - cdpc/models
      - cdpc/mpc.py
      - cdpc/paths.py
      - cdpc/protocol.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}   # Protocol reads D_tar's states (the noise's ranges) and labels
      - data/cdpc/${item.task}/seed${item.seed}/models
      - data/cdpc/${item.task}/seed${item.seed}/decoder_cdpc
    params:
      - model_noise.planner
      - mpc
      - evaluation
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/notebooks/model_noise/${item.task}/${item.seed}/${item.alpha}.ipynb:
          persist: true
    metrics:
      - metrics/model_noise/${item.task}/seed${item.seed}/${item.alpha}.json:
          cache: false
          persist: true

  model_noise_table:  # Table 3 over seeds: CDPC at each alpha, paired with alpha = 0 and with SAC-Off-TR
    cmd: python -m cdpc.stage model_noise_table
    meta: {default_minutes: 0.2}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/model_noise_table.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/io.py
      - cdpc/methods.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/results.py
      - cdpc/stage.py
      - cdpc/statistics.py
      - cdpc/study.py
      - metrics/model_noise
      - metrics/cdpc         # SAC-Off-TR's returns on the same initial states
    params:
      - model_noise
    outs:
      - data/notebooks/model_noise_table.ipynb:
          persist: true
      - figures/model_noise:
          cache: false
          persist: true
    metrics:
      - metrics/model_noise.json:
          cache: false
          persist: true
      - metrics/model_noise.csv:
          cache: false
          persist: true

  # ---- The decoder on what the planner asks (issue 14): among the candidates from one state, does
  # each decoder rank them as their true returns do? Validation episodes; true returns by set_state.
  candidate_ranking:
    matrix:
      task: ${study.tasks}
      seed: ${study.seeds}
    cmd: python -m cdpc.stage candidate_ranking ${item.task}/${item.seed}
    meta: {default_minutes: 2}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/candidate_ranking.py
      - cdpc/__init__.py
      - cdpc/baselines/__init__.py
      - cdpc/baselines/cat_tr.py
      - cdpc/baselines/offline_sac.py
      - cdpc/baselines/reward_model.py
      - cdpc/candidate_ranking.py
      - cdpc/config.py
      - cdpc/data
      - cdpc/decoder_training.py
      - cdpc/envs
      - cdpc/evaluate.py
      - cdpc/experts.py
      - cdpc/imagination.py
      - cdpc/io.py
      - cdpc/losses.py
      - cdpc/models
      - cdpc/mpc.py
      - cdpc/paths.py
      - cdpc/protocol.py
      - cdpc/resume.py
      - cdpc/returns.py
      - cdpc/rollouts.py
      - cdpc/sb3_resume.py
      - cdpc/stage.py
      - cdpc/study.py
      - cdpc/threads.py
      - data/tasks/${item.task}   # Protocol reads D_tar's episodes and labels (preference accuracy)
      - data/cdpc/${item.task}/seed${item.seed}/models
      - data/cdpc/${item.task}/seed${item.seed}/decoder_cdpc
      - data/cdpc/${item.task}/seed${item.seed}/decoder_no_pref
      - data/cdpc/${item.task}/seed${item.seed}/dcc
      - data/cdpc/${item.task}/seed${item.seed}/cmd
      - data/cdpc/${item.task}/seed${item.seed}/cat_tr
    params:
      - mpc
      - evaluation
      - decoder.gamma
      - data.max_episode_steps
    outs:
      - data/notebooks/candidate_ranking/${item.task}/${item.seed}.ipynb:
          persist: true
    metrics:
      - metrics/candidate_ranking/${item.task}/seed${item.seed}.json:
          cache: false
          persist: true
      - metrics/candidate_ranking/${item.task}/seed${item.seed}.csv:
          cache: false
          persist: true

  candidate_ranking_figure:   # each decoder over seeds: within-state rank correlations beside preference accuracy
    foreach: ${study.tasks}
    do:
      cmd: python -m cdpc.stage candidate_ranking_figure ${key}
      meta: {default_minutes: 0.2}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - notebooks/candidate_ranking_figure.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/envs/__init__.py
        - cdpc/envs/families.py
        - cdpc/envs/morphology.py
        - cdpc/envs/mujoco_envs.py
        - cdpc/envs/mujoco_pairs.py
        - cdpc/envs/pairs.py
        - cdpc/envs/robosuite_envs.py
        - cdpc/envs/robosuite_pairs.py
        - cdpc/envs/robosuite_rewards.py
        - cdpc/envs/source_rewards.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/stage.py
        - cdpc/study.py
        - metrics/candidate_ranking/${key}
      params:
        - study.seeds
      outs:
        - data/notebooks/candidate_ranking_figure/${key}.ipynb:
            persist: true
        - figures/candidate_ranking/${key}.png:
            cache: false
            persist: true
        - figures/candidate_ranking/${key}.pdf:
            cache: false
            persist: true
      metrics:
        - metrics/candidate_ranking/${key}.json:
            cache: false
            persist: true
        - metrics/candidate_ranking/${key}.csv:
            cache: false
            persist: true

  episode_video:      # App. E: CDPC's evaluation episode 0 in the target beside its decoded source states
    foreach: ${study.tasks}
    do:
      cmd: python -m cdpc.stage episode_video ${key}
      meta: {default_minutes: 0.3}   # rough wall time, default profile (stage.check_inputs)
      deps:
        - notebooks/episode_video.py
        - cdpc/__init__.py
        - cdpc/config.py
        - cdpc/data
        - cdpc/envs
        - cdpc/evaluate.py
        - cdpc/experts.py
        - cdpc/imagination.py
        - cdpc/io.py
        - cdpc/methods.py
        - cdpc/models
        - cdpc/mpc.py
        - cdpc/paths.py
        - cdpc/plots.py
        - cdpc/protocol.py
        - cdpc/results.py
        - cdpc/returns.py
        - cdpc/rollouts.py
        - cdpc/sb3_resume.py
        - cdpc/stage.py
        - cdpc/study.py
        - cdpc/threads.py
        - cdpc/video.py
        - data/tasks/${key}
        - data/cdpc/${key}/seed${study.seeds[0]}/models
        - data/cdpc/${key}/seed${study.seeds[0]}/decoder_cdpc
        - metrics/cdpc/${key}/seed${study.seeds[0]}/evaluate_returns.csv   # the episode's return, checked
      params:
        - study.seeds
        - mpc
        - evaluation
        - decoder.gamma
        - data.max_episode_steps
      outs:
        - data/notebooks/episode_video/${key}.ipynb:
            persist: true
        - figures/video/${key}.gif:
            cache: false
            persist: true
        - figures/video/${key}_strip.png:
            cache: false
            persist: true
        - figures/video/${key}_strip.pdf:
            cache: false
            persist: true

  claims:             # the study's headline: each claim of the paper, holds / does not hold / not tested
    cmd: python -m cdpc.stage claims
    meta: {default_minutes: 0.3}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/claims.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/io.py
      - cdpc/methods.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/results.py
      - cdpc/stage.py
      - cdpc/statistics.py
      - cdpc/study.py
      - metrics/cdpc         # every method's per-seed returns and accuracies, of every task
      - metrics/gridworld.json
      - metrics/gridworld_runs.csv
      - metrics/model_noise.json   # Table 3, paired with SAC-Off-TR
      - metrics/data_sweeps        # Fig. 5, 9, 10: every method at each value of D_tar's size, alpha and beta
    params:
      - study.tasks
      - study.seeds
    outs:
      - data/notebooks/claims.ipynb:
          persist: true
      - figures/claims:
          cache: false
          persist: true
    metrics:
      - metrics/claims.json:
          cache: false
          persist: true
      - metrics/claims.csv:
          cache: false
          persist: true

  morphologies:       # Fig. 4: every pair's source and target env, as the pipeline's envs render them
    cmd: python -m cdpc.stage morphologies
    meta: {default_minutes: 1}   # rough wall time, default profile (stage.check_inputs)
    deps:
      - notebooks/morphologies.py
      - cdpc/__init__.py
      - cdpc/config.py
      - cdpc/envs/__init__.py
      - cdpc/envs/families.py
      - cdpc/envs/morphology.py
      - cdpc/envs/mujoco_envs.py
      - cdpc/envs/mujoco_pairs.py
      - cdpc/envs/pairs.py
      - cdpc/envs/robosuite_envs.py
      - cdpc/envs/robosuite_pairs.py
      - cdpc/envs/robosuite_rewards.py
      - cdpc/envs/source_rewards.py
      - cdpc/io.py
      - cdpc/methods.py
      - cdpc/paths.py
      - cdpc/plots.py
      - cdpc/stage.py
      - cdpc/study.py
    outs:
      - data/notebooks/morphologies.ipynb:
          persist: true
      - figures/morphologies:
          cache: false
          persist: true

plots:
  - gridworld training loss:
      template: linear
      x: step
      y:
        metrics/gridworld_training.csv: [DCC, CDPC]
      title: "gridworld: median training loss over initialisations"
      x_label: gradient step
      y_label: total loss
