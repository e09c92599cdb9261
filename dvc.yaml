# The study's pipeline. Each notebook stage runs `python -m cdpc.stage NAME`, which
# validates params.yaml, then executes notebooks/NAME.py with `papermill -k cdpc`.
# persist: outputs are replaced only when a run succeeds (DVC would otherwise delete them
# before the command starts, even if it then fails on a bad parameter).
stages:
  gridworld:
    cmd: python -m cdpc.stage gridworld
    deps:
      - notebooks/gridworld.py
      - cdpc/gridworld.py
      - cdpc/plots.py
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
      deps:
        - notebooks/expert.py
        - cdpc/experts.py
        - cdpc/envs
      params:
        - experts.seed
        - experts.eval_every
        - experts.eval_episodes
        - experts.checkpoint_every
        - experts.sac
        - experts.source_steps.${key}
      outs:
        - data/experts/${key}:       # persist: a killed run resumes from its checkpoint
            persist: true
        - data/notebooks/expert_source/${key}.ipynb
      metrics:
        - metrics/experts/${key}.json:
            cache: false
      plots:
        - metrics/experts/${key}_curve.csv:
            cache: false
            x: step
            y: return_mean
            title: "${key}: SAC expert learning curve"
            x_label: environment steps
            y_label: evaluation return (deterministic)

  expert_target:      # SAC expert per target env: the D_tar expert, the performance reference
    foreach: ${experts.target_steps}
    do:
      cmd: python -m cdpc.stage expert_target ${key}
      deps:
        - notebooks/expert.py
        - cdpc/experts.py
        - cdpc/envs
      params:
        - experts.seed
        - experts.eval_every
        - experts.eval_episodes
        - experts.checkpoint_every
        - experts.sac
        - experts.target_steps.${key}
      outs:
        - data/experts/${key}:       # persist: a killed run resumes from its checkpoint
            persist: true
        - data/notebooks/expert_target/${key}.ipynb
      metrics:
        - metrics/experts/${key}.json:
            cache: false
      plots:
        - metrics/experts/${key}_curve.csv:
            cache: false
            x: step
            y: return_mean
            title: "${key}: SAC expert learning curve"
            x_label: environment steps
            y_label: evaluation return (deterministic)

  data_target:        # D_tar and its preference labels, per target env
    foreach: ${experts.target_steps}
    do:
      cmd: python -m cdpc.stage data_target ${key}
      deps:
        - notebooks/target_data.py
        - cdpc/data
        - data/experts/${key}/expert.zip
      params:
        - data.seed
        - data.transitions
        - data.expert_ratio
        - preferences
      outs:
        - data/target/${key}
        - data/notebooks/data_target/${key}.ipynb
      metrics:
        - metrics/data/${key}.json:
            cache: false

  data_source:        # source-domain rollouts with rewards, per source env
    foreach: ${experts.source_steps}
    do:
      cmd: python -m cdpc.stage data_source ${key}
      deps:
        - notebooks/source_data.py
        - cdpc/data
        - data/experts/${key}/expert.zip
      params:
        - data.seed
        - data.source_transitions
        - data.source_expert_ratio
      outs:
        - data/source/${key}
        - data/notebooks/data_source/${key}.ipynb
      metrics:
        - metrics/data/${key}.json:
            cache: false

plots:
  - gridworld training loss:
      template: linear
      x: step
      y:
        metrics/gridworld_training.csv: [DCC, CDPC]
      title: "gridworld: median training loss over initialisations"
      x_label: gradient step
      y_label: total loss
