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
      - cdpc/stage.py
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

plots:
  - gridworld training loss:
      template: linear
      x: step
      y:
        metrics/gridworld_training.csv: [DCC, CDPC]
      title: "gridworld: median training loss over initialisations"
      x_label: gradient step
      y_label: total loss
